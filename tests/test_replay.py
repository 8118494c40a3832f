"""Tests of robot_safety.replay: loading, the embedded meshcat scene, and the page in Chromium."""

from __future__ import annotations

import base64
import gzip
import html
import io
import json
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import matplotlib.image
import numpy as np
import pinocchio as pin
import pytest
import umsgpack

from robot_safety.errors import InputError
from robot_safety.replay import (
    STATE_COLORS,
    ReplayTrajectory,
    arrow_scale,
    load_replay_trajectory,
    margin_states,
    replay_frame_indices,
    validate_replay_trajectory,
    write_replay,
)
from robot_safety.robot import load_panda_arm

Q0 = np.array([0.0, 0.2, 0.0, -2.2, 0.0, 2.4, 0.785])
F_LIMIT = -8.0  # [N]
DURATION = 10.0  # [s]
DT = 1e-3  # [s]
FPS = 50.0
N_FRAMES = int(round(DURATION * FPS)) + 1  # both ends shown
MAX_PAGE_BYTES = 10e6  # six arms of 10 s at 50 fps (meshes embedded once, compressed)
# Times [s] of the synthetic force ramp (see make_trajectory) in each safety state.
T_FREE, T_SAFE, T_NEAR, T_VIOLATED = 0.5, 4.0, 7.0, 8.5


def make_trajectory(peak_force: float = -10.0, phase: float = 0.0) -> dict[str, np.ndarray]:
    """10 s at 1 kHz from real Panda kinematics; contact force ramps from 0 to ``peak_force``.

    Free motion until 1 s, then f_true = peak_force * (t - 1) / 8 until 9 s, then held; with
    the default peak it crosses amber (margin in [0, 1] N) at 6.6-7.4 s and the limit at 7.4 s.
    """
    arm = load_panda_arm()
    model, data = arm.model, arm.model.createData()
    tcp = arm.frame_id("panda_hand_tcp")
    t = np.arange(0.0, DURATION + DT / 2, DT)
    amplitude = np.array([0.08, 0.04, 0.04, 0.04, 0.03, 0.03, 0.03])  # [rad]
    q = Q0 + amplitude * np.sin(2 * np.pi * t[:, None] / DURATION + phase)
    p_tcp = np.empty((t.size, 3))
    for i, qi in enumerate(q):
        pin.framesForwardKinematics(model, data, qi)
        p_tcp[i] = data.oMf[tcp].translation
    f_true = peak_force * np.clip((t - 1.0) / 8.0, 0.0, 1.0)
    return {"t": t, "q": q, "p_tcp": p_tcp, "f_true": f_true, "margin": f_true - F_LIMIT,
            "normal": np.array([0.0, 0.0, 1.0]),
            "plane_point": np.array([0.0, 0.0, float(p_tcp[:, 2].min())]),
            "f_limit": np.array(F_LIMIT)}


def decode_steps(page: str) -> tuple[list[dict], list[tuple[str, str]]]:
    """The meshcat commands and the clone steps embedded in a replay page."""
    block = re.search(r"var REPLAY_STEPS = (\[.*?\n\]);", page, re.S)
    assert block, "no REPLAY_STEPS array in the page"
    steps = json.loads(block.group(1))
    commands = [umsgpack.unpackb(base64.b64decode(s[1])) if s[0] == "cmd" else
                umsgpack.unpackb(gzip.decompress(base64.b64decode(s[1])))
                for s in steps if s[0] in ("cmd", "gz")]
    assert any(s[0] == "gz" for s in steps)  # the meshes and the animation are compressed
    clones = [(s[1], s[2]) for s in steps if s[0] == "clone"]
    assert len(commands) + len(clones) == len(steps)
    return commands, clones


@pytest.fixture(scope="module")
def trajectory() -> dict[str, np.ndarray]:
    return make_trajectory()


@pytest.fixture(scope="module")
def single_page(trajectory, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("replay") / "single" / "replay.html"
    return write_replay({"gpracbf": trajectory}, out, fps=FPS, title="test replay")


@pytest.fixture(scope="module")
def compare_page(tmp_path_factory) -> tuple[Path, list[str]]:
    names = ["none", "cbf", "acbf", "racbf", "gpcbf", "gpracbf"]
    trajs = {n: make_trajectory(peak_force=-6.0 - 1.5 * i, phase=0.3 * i)
             for i, n in enumerate(names)}
    out = tmp_path_factory.mktemp("replay") / "compare.html"
    return write_replay(trajs, out, fps=FPS), names


# ------------------------------------------------------------------------------- loading


def test_load_round_trip(tmp_path, trajectory):
    path = tmp_path / "trajectory.npz"
    extra = {"f_meas": trajectory["f_true"] + 0.1, "u_safe": np.zeros_like(trajectory["t"])}
    np.savez(path, **trajectory, **extra)
    loaded = load_replay_trajectory(path)
    assert isinstance(loaded, ReplayTrajectory) and len(loaded) == len(trajectory["t"])
    assert loaded.workpieces is None and loaded.normal_true is None  # a plane run
    for key in ("t", "q", "p_tcp", "f_true", "margin", "normal", "plane_point", "f_limit"):
        np.testing.assert_allclose(getattr(loaded, key), trajectory[key])
    # a file without the arm's names (version 0.1) is the Panda
    assert loaded.arm.robot == "panda" and loaded.arm.model.nq == 7
    assert isinstance(loaded.f_limit, float)
    assert validate_replay_trajectory(loaded) is loaded  # checked once


def test_missing_optional_keys_are_derived(trajectory):
    data = {k: v for k, v in trajectory.items() if k not in ("margin", "plane_point")}
    out = validate_replay_trajectory(data)
    np.testing.assert_allclose(out.margin, trajectory["f_true"] - F_LIMIT)
    first_contact = np.flatnonzero(trajectory["f_true"] < 0)[0]
    np.testing.assert_allclose(out.plane_point, trajectory["p_tcp"][first_contact])
    data = {k: v for k, v in trajectory.items() if k != "f_limit"}
    assert validate_replay_trajectory(data).f_limit == pytest.approx(F_LIMIT)


def _bad_files(tmp: Path, traj: dict[str, np.ndarray]) -> dict[str, tuple[Path, str]]:
    text = tmp / "notes.npz"
    text.write_text("this is not a numpy archive\n")
    point_mass = tmp / "point_mass.npz"
    np.savez(point_mass, t=traj["t"], f_true=traj["f_true"], margin=traj["margin"])
    bad_q = tmp / "bad_q.npz"
    np.savez(bad_q, **{**traj, "q": np.zeros((traj["t"].size, 9))})
    npy = tmp / "single.npy"
    np.save(npy, traj["t"])
    no_margin = tmp / "no_margin.npz"
    np.savez(no_margin, **{k: v for k, v in traj.items() if k not in ("margin", "f_limit")})
    forged = tmp / "forged.npz"  # a header that declares (1e12, 7) doubles: 56 TB
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False,
                                                  "shape": (10**12, 7)})
    with zipfile.ZipFile(forged, "w") as zf:
        zf.writestr("q.npy", header.getvalue() + bytes(64))
    objects = tmp / "objects.npz"
    np.savez(objects, **{**traj, "filter": np.array([{"a": 1}], dtype=object)})
    return {
        "missing": (tmp / "nope" / "trajectory.npz", "does not exist"),
        "directory": (tmp, "is a directory"),
        "not npz": (text, "is not an .npz archive: replay reads the <filter>/trajectory.npz"),
        "npy": (npy, "holds a single array (.npy), not an .npz archive"),
        "forged": (forged, "array 'q' declares shape (1000000000000, 7) (5.6e+13 bytes) but the "
                           "archive holds"),
        "objects": (objects, "array 'filter' holds Python objects (pickled data), which replay "
                             "never loads"),
        "no q": (point_mass, "missing arm key(s) 'q', 'p_tcp', 'normal'"),
        "bad q": (bad_q, "'q' has shape (10001, 9), expected (N, 7) with N = len(t) = 10001"),
        "no margin": (no_margin, "missing key(s) 'margin' or 'f_limit'"),
    }


@pytest.mark.parametrize("case", ["missing", "directory", "not npz", "npy", "forged", "objects",
                                  "no q", "bad q", "no margin"])
def test_load_rejects_bad_files(tmp_path, trajectory, case):
    path, expected = _bad_files(tmp_path, trajectory)[case]
    with pytest.raises(InputError) as info:
        load_replay_trajectory(path)
    message = str(info.value)
    assert expected in message
    assert "\n" not in message
    if case == "no q":
        assert "point_mass trajectory has no arm joints" in message


def test_write_replay_rejects_bad_arguments(tmp_path, trajectory):
    with pytest.raises(InputError, match="no trajectory"):
        write_replay({}, tmp_path / "x.html")
    with pytest.raises(InputError, match="fps must be a positive number"):
        write_replay({"a": trajectory}, tmp_path / "x.html", fps=0.0)
    broken = {**trajectory, "p_tcp": np.full_like(trajectory["p_tcp"], np.nan)}
    with pytest.raises(InputError, match="trajectory 'a': 'p_tcp' holds NaN"):
        write_replay({"a": broken}, tmp_path / "x.html")
    assert not list(tmp_path.iterdir())


def test_margin_states_thresholds():
    margin = np.array([-0.01, 0.0, 0.5, 1.0, 1.01, 8.0])
    np.testing.assert_array_equal(margin_states(margin), [2, 1, 1, 1, 0, 0])


def test_frame_indices_real_time():
    t = np.arange(0.0, DURATION + DT / 2, DT)
    idx = replay_frame_indices(t, FPS)
    assert idx.size == N_FRAMES
    np.testing.assert_array_equal(np.diff(idx), 20)
    assert idx[0] == 0 and idx[-1] == t.size - 1
    # Coarser data than the frame rate: every sample is shown, the last one included.
    coarse = np.array([0.0, 0.1, 0.25, 0.3])
    np.testing.assert_array_equal(replay_frame_indices(coarse, FPS), [0, 1, 2, 3])


# ------------------------------------------------------------------------ embedded scene


def test_single_page_is_self_contained(single_page):
    page = single_page.read_text(encoding="utf-8")
    assert single_page.stat().st_size <= MAX_PAGE_BYTES
    assert "MeshCat.Viewer" in page  # the viewer is inlined
    assert not re.search(r"<script[^>]*\bsrc\s*=", page, re.I)
    assert not re.search(r"<(link|img|iframe)\b", page, re.I)
    assert not re.search(r"fetch\(\s*[\"']https?:", page)
    assert not re.search(r"(src|href)\s*=\s*[\"']?https?:", page, re.I)
    assert "viewer.connect" not in page  # no websocket to a server
    assert "<title>test replay</title>" in page


def test_single_page_animation(single_page, trajectory):
    commands, clones = decode_steps(single_page.read_text(encoding="utf-8"))
    animations = [c for c in commands if c["type"] == "set_animation"]
    assert len(animations) == 1
    clips = {a["path"]: a["clip"] for a in animations[0]["animations"]}
    idx = replay_frame_indices(trajectory["t"], FPS)
    for path, clip in clips.items():
        assert clip["fps"] == FPS
        for track in clip["tracks"]:
            assert len(track["keys"]) == N_FRAMES, (path, track["name"])
            assert track["keys"][-1]["time"] / FPS == pytest.approx(DURATION)

    # Each mesh file is embedded once; the second finger reuses the first one's mesh.
    meshes = [c for c in commands if c["type"] == "set_object"
              and c["object"]["object"]["type"] == "_meshfile_object"]
    arm = load_panda_arm()
    assert len(meshes) + len(clones) == len(arm.visual_model.geometryObjects)
    assert len(clones) == 1

    # The hand follows pinocchio's forward kinematics of the true q.
    root = "/meshcat/replay/gpracbf"
    data, gdata = arm.model.createData(), pin.GeometryData(arm.visual_model)
    hand = arm.visual_model.getGeometryId("panda_hand_0")
    keys = {t["name"]: t["keys"] for t in clips[f"{root}/arm/visuals/panda_hand_0"]["tracks"]}
    for frame in (0, 137, N_FRAMES - 1):
        pin.forwardKinematics(arm.model, data, trajectory["q"][idx[frame]])
        pin.updateGeometryPlacements(arm.model, data, arm.visual_model, gdata)
        np.testing.assert_allclose(keys[".position"][frame]["value"],
                                   gdata.oMg[hand].translation, atol=1e-6)
        quat = pin.Quaternion(gdata.oMg[hand].rotation).coeffs()
        assert abs(np.dot(keys[".quaternion"][frame]["value"], quat)) == pytest.approx(1, abs=1e-6)

    # The force arrow sits on the TCP and exactly one colour shows, iff in contact.
    arrow = {t["name"]: t["keys"] for t in clips[f"{root}/contact_force"]["tracks"]}
    positions = np.array([k["value"] for k in arrow[".position"]])
    np.testing.assert_allclose(positions, trajectory["p_tcp"][idx], atol=1e-6)
    visible = np.array([[k["value"] for k in clips[f"{root}/contact_force/shaft/{s}"]["tracks"][0]
                         ["keys"]] for s in ("safe", "near", "violated")])
    in_contact = trajectory["f_true"][idx] < 0
    np.testing.assert_array_equal(visible.sum(axis=0), in_contact.astype(int))
    states = margin_states(trajectory["margin"][idx])
    np.testing.assert_array_equal(np.argmax(visible, axis=0)[in_contact], states[in_contact])
    assert {0, 1, 2} <= set(states[in_contact].tolist())  # the ramp crosses every state
    shaft = {t["name"]: t["keys"] for t in clips[f"{root}/contact_force/shaft"]["tracks"]}
    length = np.array([k["value"][1] for k in shaft[".scale"]])
    frame = int(np.argmin(np.abs(trajectory["t"][idx] - T_VIOLATED)))
    scale = arrow_scale(10.0)  # the ramp's peak |f_c|
    assert scale == 0.025  # 0.3 m / 10 N = 3 cm/N, rounded down to a round number
    head = min(0.035, 0.5 * scale * abs(trajectory["f_true"][idx[frame]]))
    assert length[frame] + head == pytest.approx(scale * abs(trajectory["f_true"][idx[frame]]))
    # The limit disc sits on the arrow's axis at |f_limit| and shows iff in contact.
    mark = [c for c in commands if c["type"] == "set_transform"
            and c["path"] == f"{root}/contact_force/limit"]
    assert mark[0]["matrix"][13] == pytest.approx(scale * abs(F_LIMIT))
    mark_visible = [k["value"] for k in clips[f"{root}/contact_force/limit"]["tracks"][0]["keys"]]
    np.testing.assert_array_equal(mark_visible, in_contact)


def test_arrow_scale_is_round_and_fits():
    for force in (0.3, 1.0, 7.7, 8.0, 12.0, 15.0, 40.0, 1234.5):
        scale = arrow_scale(force)
        # m 10^k divided by 10^k: within a few u of m (1e-9 admits no other mantissa)
        mantissa = scale / 10.0 ** np.floor(np.log10(scale) + 1e-12)
        assert min(abs(mantissa - m) for m in (1.0, 2.0, 2.5, 5.0)) < 1e-9, (force, scale)
        assert 0.4 * 0.3 <= scale * force <= 0.3 + 1e-12, (force, scale)
    assert arrow_scale(0.0) == arrow_scale(float("nan")) == 0.01


def test_page_readout_data_follows_the_trajectory(single_page, trajectory):
    page = single_page.read_text(encoding="utf-8")
    found = re.search(r"var REPLAY_READOUT = (\{.*?\});\n", page, re.S)
    assert found, "no readout data in the page"
    readout = json.loads(found.group(1))
    (arm,) = readout["arms"]
    idx = replay_frame_indices(trajectory["t"], FPS)
    np.testing.assert_allclose(arm["t"], trajectory["t"][idx], atol=1e-6)
    np.testing.assert_allclose(arm["f"], trajectory["f_true"][idx], atol=1e-3)
    np.testing.assert_allclose(arm["m"], trajectory["margin"][idx], atol=1e-3)
    assert arm["min_margin"] == pytest.approx(float(trajectory["margin"].min()), abs=1e-3)
    assert arm["below"] == int(np.sum(trajectory["margin"] < 0))
    # the readout words a frame's margin, never a verdict: this run violated (below > 0), and
    # where its force is back within the limit the page must not call it "safe"
    assert arm["below"] > 0 and readout["states"] == ["clear", "near limit", "violated"]
    assert "safe" not in " ".join(readout["states"])


@pytest.mark.parametrize(("key", "value", "unit"), [("q", 1e300, "rad"), ("p_tcp", 1e30, "m"),
                                                    ("f_true", -1e30, "N")])
def test_implausible_values_are_refused(tmp_path, trajectory, key, value, unit):
    data = {k: np.array(v, copy=True) for k, v in trajectory.items()}
    data[key][100] = value
    path = tmp_path / "huge.npz"
    np.savez(path, **data)
    with pytest.raises(InputError, match=rf"'{key}' holds .* {unit} at index \(100"):
        load_replay_trajectory(path)


def test_compare_page_places_and_labels_every_arm(compare_page):
    path, names = compare_page
    assert path.stat().st_size <= MAX_PAGE_BYTES
    commands, clones = decode_steps(path.read_text(encoding="utf-8"))
    roots = {c["path"]: c["matrix"] for c in commands if c["type"] == "set_transform"
             and re.fullmatch(r"/meshcat/replay/[^/]+", c["path"])}
    assert sorted(roots) == sorted(f"/meshcat/replay/{n}" for n in names)
    y = [roots[f"/meshcat/replay/{n}"][13] for n in names]  # column-major translation y
    np.testing.assert_allclose(np.diff(y), 0.6, atol=1e-6)
    meshes = [c for c in commands if c["type"] == "set_object"
              and c["object"]["object"]["type"] == "_meshfile_object"]
    assert len(meshes) == 10  # embedded once, cloned for the other arms
    assert len(clones) == 1 + 11 * (len(names) - 1)
    texts = [tex["text"] for c in commands if c["type"] == "set_object"
             for tex in c["object"].get("textures", []) if tex.get("type") == "_text"]
    for name in names:
        assert name in texts
    clips = commands[-1]["animations"]
    assert commands[-1]["type"] == "set_animation"
    assert {a["path"].split("/")[3] for a in clips} == set(names)


# ---------------------------------------------------------------------------- in Chromium


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome", "/usr/bin/chromium"):
        found = shutil.which(name)
        if found:
            return found
    pytest.skip("!!! CHROMIUM NOT FOUND: the replay page was NOT rendered or checked in a "
                "browser. Install it (e.g. `apt-get install -y chromium`) to run this test. !!!")


def _run_chromium(url: str, tmp: Path, *mode: str) -> str:
    profile = tmp / f"profile-{len(list(tmp.iterdir()))}"
    args = [_chromium(), "--headless", "--no-sandbox", "--disable-gpu",
            "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-quic",
            "--no-first-run", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", f"--user-data-dir={profile}", "--window-size=1280,800",
            "--virtual-time-budget=2000", *mode, url]
    result = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    return result.stdout


def _screenshot(page: Path, t: float, tmp: Path) -> np.ndarray:
    png = tmp / f"shot-{t:g}.png"
    _run_chromium(f"{page.as_uri()}#t={t:g}", tmp, f"--screenshot={png}")
    rgb = matplotlib.image.imread(png)[..., :3]
    return np.round(rgb * 255).astype(int)


def _near(rgb: np.ndarray, color: int, tol: int = 40) -> np.ndarray:
    target = np.array([(color >> 16) & 255, (color >> 8) & 255, color & 255])
    return np.all(np.abs(rgb - target) <= tol, axis=-1)


@pytest.mark.browser
def test_page_renders_in_chromium(single_page, tmp_path):
    dom = _run_chromium(f"{single_page.as_uri()}#t={T_VIOLATED:g}", tmp_path, "--dump-dom")
    found = re.search(r'<pre id="replay-status"[^>]*>(.*?)</pre>', dom, re.S)
    assert found, "no status element in the rendered page"
    status = json.loads(html.unescape(found.group(1)))
    assert status["ok"], status
    assert status["frames"] == N_FRAMES
    assert status["duration"] == pytest.approx(DURATION)
    assert status["clones"] == 1
    # The live readout shows the paused time and the force and margin of that frame.
    i = int(np.argmin(np.abs(make_trajectory()["t"] - T_VIOLATED)))
    f = make_trajectory()["f_true"][i]
    assert f"t = {T_VIOLATED:.2f} s" in status["readout"]
    assert f"\u2212{abs(f):.2f} N" in status["readout"]
    assert "violated" in status["readout"]

    shots = {t: _screenshot(single_page, t, tmp_path)
             for t in (T_FREE, T_SAFE, T_NEAR, T_VIOLATED)}
    for t, rgb in shots.items():
        scene = rgb[300:]  # below the legend and the label
        grey = (scene.min(axis=-1) > 170) & (np.ptp(scene, axis=-1) < 25)
        assert grey.mean() > 0.01, f"t={t}: no white Panda links drawn (blank WebGL canvas?)"
        assert len(np.unique(scene.reshape(-1, 3), axis=0)) > 500, f"t={t}: flat image"
    # The arrow's colour follows the margin, and it is hidden out of contact: count the pixels
    # of each arrow colour against the free-motion frame (meshcat's axes have red and green).
    counts = {t: np.array([_near(rgb[300:], c).sum() for c in STATE_COLORS])
              for t, rgb in shots.items()}
    for t, state in ((T_SAFE, 0), (T_NEAR, 1), (T_VIOLATED, 2)):
        extra = counts[t] - counts[T_FREE]
        assert extra[state] > 40, (t, counts)
        assert np.delete(extra, state).max() < extra[state] / 4, (t, counts)


def test_an_archive_that_expands_too_far_is_refused_before_loading(tmp_path, monkeypatch):
    import robot_safety.replay.trajectory as replay_trajectory

    path = tmp_path / "bomb.npz"
    np.savez_compressed(path, q=np.zeros((200_000, 7)))  # 11 MB of zeros, ~30 kB on disk
    monkeypatch.setattr(replay_trajectory, "MAX_TRAJECTORY_BYTES", 1_000_000)
    with pytest.raises(InputError, match="expands to"):
        replay_trajectory.load_replay_trajectory(path)


def test_the_placements_are_those_the_visualizer_sends(trajectory):
    """The replay's frames, computed from Pinocchio's placements, equal what meshcat's
    visualizer sends for each frame (``display``), bit for bit, for every mesh of the Panda."""
    import meshcat
    from pinocchio.visualize import MeshcatVisualizer

    from robot_safety.replay import _placements, _placements_by_display, _RecordingWindow, _Scene

    arm = load_panda_arm()
    window = _RecordingWindow(_Scene())
    viz = MeshcatVisualizer(arm.model, None, arm.visual_model, copy_models=False)
    viz.initViewer(viewer=meshcat.Visualizer(window=window))
    viz.loadViewerModel(rootNodeName="test/arm")
    qs = trajectory["q"][::97]
    fast, slow = _placements(viz, window, qs), _placements_by_display(viz, window, qs)
    assert list(fast) == list(slow) and len(fast) == len(arm.visual_model.geometryObjects)
    for node in slow:
        assert fast[node].shape == (len(qs), 4, 4)
        np.testing.assert_array_equal(fast[node], slow[node])
    assert not np.allclose(slow[list(slow)[-1]][0], slow[list(slow)[-1]][-1])  # the arm moved
