"""Scales and frames of a replay, shared by its scene and its page.

The safety states a margin falls in and their colours, the samples a replay shows at a frame
rate (:func:`replay_frame_indices`), the force arrows' length per newton
(:func:`arrow_scale`), and the rigid transforms (homogeneous matrices, a rotation onto a given
z axis) the scene's nodes are placed with.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

ARROW_MAX_M = 0.3  # [m] about the length of the page's longest force arrow
NEAR_MARGIN_N = 1.0  # [N] margin at or below which the arrow turns amber
CONTACT_EPS_N = 1e-9  # [N] |f_c| above which the arrow is shown

STATE_NAMES: tuple[str, ...] = ("safe", "near", "violated")
STATE_COLORS: tuple[int, ...] = (0x22C55E, 0xF59E0B, 0xEF4444)  # green, amber, red
#: How the page's readout words a frame's state: the margin at that instant, never a verdict (a
#: run that violated earlier must not read "safe" where its force is back within the limit).
READOUT_WORDS: tuple[str, ...] = ("clear", "near limit", "violated")


def margin_states(margin: np.ndarray) -> np.ndarray:
    """Safety state per sample: 0 safe (margin > :data:`NEAR_MARGIN_N`), 1 near, 2 violated.

    Args:
        margin: true margin ``f_c - f_limit`` [N], any shape.

    Returns:
        int array of the shape of ``margin``; indexes :data:`STATE_NAMES` / :data:`STATE_COLORS`.
    """
    margin = np.asarray(margin, dtype=float)
    return np.where(margin < 0.0, 2, np.where(margin <= NEAR_MARGIN_N, 1, 0))


def replay_frame_indices(t: np.ndarray, fps: float) -> np.ndarray:
    """Pick the samples a replay shows: the nearest to every ``1/fps`` tick, plus the last.

    Args:
        t: sample times [s] of shape (N,), non-decreasing.
        fps: replay frame rate [1/s].

    Returns:
        Increasing unique indices into ``t``.
    """
    t = np.asarray(t, dtype=float)
    n_ticks = int(math.floor((t[-1] - t[0]) * fps + 1e-6)) + 1
    ticks = t[0] + np.arange(n_ticks) / fps
    right = np.clip(np.searchsorted(t, ticks), 0, t.size - 1)
    left = np.clip(right - 1, 0, t.size - 1)
    idx = np.where(np.abs(ticks - t[left]) <= np.abs(t[right] - ticks), left, right)
    idx = np.unique(np.append(idx, t.size - 1))
    return idx


def arrow_scale(max_force_n: float) -> float:
    """Arrow length per newton [m/N]: a round 1, 2, 2.5 or 5 x 10^k.

    ``max_force_n`` is drawn at most :data:`ARROW_MAX_M` long (and at least 0.4 of it).

    Args:
        max_force_n: the largest ``|f_c|`` (or ``|f_limit|``) the page shows [N]; <= 0 gives
            1 cm/N.
    """
    if not (math.isfinite(max_force_n) and max_force_n > 0.0):
        return 0.01
    raw = ARROW_MAX_M / max_force_n
    decade = 10.0 ** math.floor(math.log10(raw))
    return max(m * decade for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * decade <= raw * (1 + 1e-12))


def _translation(p: Any) -> np.ndarray:
    return _homogeneous(np.eye(3), p)


def _homogeneous(rot: np.ndarray, p: Any) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = rot
    m[:3, 3] = np.asarray(p, dtype=float)
    return m


def _frame_with_z(z: np.ndarray) -> np.ndarray:
    """Rotation whose third column is the unit vector ``z``, first column close to world x."""
    z = np.asarray(z, dtype=float) / np.linalg.norm(z)
    ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = ref - (ref @ z) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])
