"""The distributions a sweep varies a config key by (``--vary KEY=DIST``).

:class:`Dist` is one parsed DIST (``uniform``, ``loguniform``, ``normal`` or ``choice``) and
draws a value with a given random generator; :func:`parse_dist` and :func:`parse_vary` read
them from the command line's text, refusing a malformed one naming the key.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from robot_safety.errors import ConfigError

_DIST = re.compile(r"^\s*(uniform|loguniform|normal|choice)\s*\((.*)\)\s*$")


@dataclass(frozen=True)
class Dist:
    """A distribution of one config key.

    ``uniform(a, b)``, ``loguniform(a, b)``, ``normal(mu, sigma)`` or ``choice(v1, v2, ...)``.
    """

    kind: str
    args: tuple[float, ...]

    def sample(self, rng: np.random.Generator) -> float:
        """One value drawn with ``rng``."""
        a = self.args
        if self.kind == "uniform":
            return float(rng.uniform(a[0], a[1]))
        if self.kind == "loguniform":
            return float(math.exp(rng.uniform(math.log(a[0]), math.log(a[1]))))
        if self.kind == "normal":
            return float(rng.normal(a[0], a[1]))
        return float(a[int(rng.integers(len(a)))])

    def __str__(self) -> str:
        return f"{self.kind}({', '.join(f'{v:g}' for v in self.args)})"


def parse_dist(text: str, key: str = "") -> Dist:
    """Parse a DIST; raises :class:`ConfigError` naming ``key`` and what is wrong."""
    where = f"--vary {key}" if key else "--vary"
    m = _DIST.match(text)
    if not m:
        raise ConfigError(f"{where}: '{text}' is not a distribution (uniform(a,b), "
                          f"loguniform(a,b), normal(mu,sigma) or choice(v1,v2,...))")
    kind, body = m.group(1), m.group(2)
    try:
        args = tuple(float(v) for v in body.split(",") if v.strip())
    except ValueError:
        raise ConfigError(f"{where}: {kind}({body}) needs numbers") from None
    if not all(math.isfinite(v) for v in args):
        raise ConfigError(f"{where}: {kind}({body}) needs finite numbers")
    if kind in ("uniform", "loguniform", "normal") and len(args) != 2:
        raise ConfigError(f"{where}: {kind} takes 2 numbers, got {len(args)}")
    if kind == "choice" and not args:
        raise ConfigError(f"{where}: choice() needs at least one value")
    if kind in ("uniform", "loguniform") and not args[0] < args[1]:
        raise ConfigError(f"{where}: {kind}(a, b) needs a < b, got {body}")
    if kind == "loguniform" and args[0] <= 0.0:
        raise ConfigError(f"{where}: loguniform(a, b) needs a > 0, got {body}")
    if kind == "normal" and args[1] <= 0.0:
        raise ConfigError(f"{where}: normal(mu, sigma) needs sigma > 0, got {body}")
    return Dist(kind, args)


def parse_vary(items: Iterable[str]) -> dict[str, Dist]:
    """``KEY=DIST`` items -> ordered key -> :class:`Dist` (a key given twice is an error)."""
    out: dict[str, Dist] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"--vary '{item}': expected KEY=DIST, e.g. "
                              f"contact.true.n=uniform(0.9,1.5)")
        if key in out:
            raise ConfigError(f"--vary {key}: given twice")
        out[key] = parse_dist(text, key)
    return out
