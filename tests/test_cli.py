import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from robot_safety.cli import main


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "robot_safety", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


@pytest.mark.parametrize("args, needle", [
    (["run", "paper_case1", "--set", "contact.true.stifness=3"],
     "unknown key 'contact.true.stifness' (allowed here: law, k, b, n, layer_depth, k_deep)"),
    (["run", "paper_case1", "--set", "contact.tru.k=3"],
     "unknown key 'contact.tru' — did you mean 'contact.true'"),
    (["run", "paper_case1", "--set", "contact.true.k=\"hard\""],
     "contact.true.k: expected a number"),
    (["run", "paper_case1", "--set", "contact.true.k=-1000"], "must be > 0"),
    (["run", "/no/such/config.toml"], "does not exist"),
    (["run", "paper_case1", "--filter", "gpracbff"], "did you mean 'gpracbf'"),
    (["compare", "paper_case1", "--filters", "cbf,magic"], "unknown filter 'magic'"),
    (["run", "paper_case1", "--seed", "abc"], "invalid int value"),
    (["run", "paper_case1", "--set", "adaptation.gamma=[10.0, 10.0]"], "tightening"),
    (["replay", "/no/such/trajectory.npz"], "does not exist"),
    (["run", "paper_case1", "--seed", "-1"], "must be >= 0"),
    (["run", "paper_case1", "--set", "sim.duration=0.0005"], "shorter than one control period"),
    (["run", "paper_case1", "--set", "sim.dt=1e-9"], "must be >= 1e-05"),
    (["run", "paper_case1", "--set", "gp.length_scales=[0, 0]"], "must be > 0"),
    (["run", "paper_case1", "--set", "gp.amplitude=[0, 0]"], "must be > 0"),
    (["run", "paper_case1", "--set", "gp.noise_std=1e-300"], "must be >= 1e-06"),
    (["run", "paper_case1", "--set", "gp.beta=1e308"], "must be <= 10000"),
    (["run", "paper_case1", "--set", "sim.dt=0.00001", "--set", "sim.duration=600"],
     "control steps per episode exceeds"),
    (["run", "paper_case1", "--set", "point_mass.x0=0.1"], "already past the limit"),
    (["run", "panda_case2", "--set", "panda.plane.normal=[0, 0, -1]"], "faces away from the tool"),
    (["bench", "--steps", "0"], "must be within"),
    (["bench", "--points", "100000"], "must be within"),
    (["replay", "x.npz", "--fps", "1e9"], "must be within"),
    (["frobnicate"], "invalid choice"),
    (["run", "panda_case2", "--set", "arm.model_error_seed=-1"],
     "arm.model_error_seed (seed of the perturbed controller model): got -1, must be >= 0"),
    (["run", "paper_case2", "--filter", "gpracbf", "--set", "filter.solver=proxsuite"],
     "filter.solver = 'proxsuite' cannot solve the SOCP of a GP filter"),
    (["run", "paper_case2", "--set", "plant=bogus"],
     "plant: 'bogus' is not allowed (allowed: point_mass, arm, mujoco)"),
    (["compare", "paper_case2", "--set", "filters=[]"], "filters: the list is empty"),
    (["compare", "paper_case2", "--filters", "none,none"], "'none' is given twice"),
    (["run", "paper_case2", "--set", "nominal.kp=" + "[" * 5000 + "]" * 5000],
     "--set nominal.kp: the value is nested too deeply"),
])
def test_bad_input_one_line_exit_2(args, needle, tmp_path):
    out = tmp_path / "out"
    r = cli(*args, "--out", str(out)) if args[0] in ("run", "compare") else cli(*args)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert needle in lines[0]
    assert "Traceback" not in r.stderr
    assert not out.exists()  # nothing written before the input was validated


def test_config_that_is_not_utf8_is_bad_input(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"plant = \"point_mass\"\n# \xff\xfe binary\n")
    r = cli("run", str(bad), "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and "not a UTF-8 text file" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "out").exists()
    r = cli("run", str(tmp_path), "--out", str(tmp_path / "out"))  # a folder, not a file
    assert r.returncode == 2 and "Traceback" not in r.stderr


@pytest.mark.parametrize("kind, needle", [
    ("bom", "starts with a UTF-8 byte-order mark (BOM, bytes EF BB BF)"),
    ("fifo", "is a FIFO (named pipe), not a TOML file"),
    ("device", "'/dev/zero' is a character device, not a TOML file"),
    ("loop", "is a loop of symbolic links"),
    ("folder", "is a folder, not a TOML file"),
    ("dangling", "is a dangling symbolic link"),
    ("deep", "tables or arrays are nested too deeply for a config"),
    ("huge", "is larger than 1 MiB"),
])
def test_a_config_that_is_not_a_toml_file_says_what_it_is(tmp_path, kind, needle):
    import os

    path = tmp_path / "c.toml"
    if kind == "bom":
        path.write_bytes(b'\xef\xbb\xbfplant = "point_mass"\n')
    elif kind == "fifo":
        os.mkfifo(path)  # reading it would block: it is never opened
    elif kind == "device":
        path = Path("/dev/zero")  # reading it would never end
    elif kind == "loop":
        path.symlink_to(path)
    elif kind == "folder":
        path.mkdir()
    elif kind == "dangling":
        path.symlink_to(tmp_path / "gone.toml")
    elif kind == "deep":
        path.write_text("x = " + "[" * 20000 + "]" * 20000 + "\n")
    else:
        path.write_text("# " + "x" * 2**20 + "\n")
    r = cli("run", str(path), "--out", str(tmp_path / "out"))
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert needle in lines[0], lines[0]
    assert not (tmp_path / "out").exists()


def test_list_names_configs_and_filters():
    r = cli("list")
    assert r.returncode == 0
    for name in ("paper_case1", "paper_case2", "none", "gpracbf"):
        assert name in r.stdout


def test_run_writes_contract_files(tmp_path):
    out = tmp_path / "run"
    r = cli("run", "paper_case1", "--filter", "racbf", "--out", str(out), "--seed", "3",
            "--set", "sim.duration=2.0")
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["scenario"] == "paper_case1" and s["plant"] == "point_mass" and s["seed"] == 3
    assert s["f_limit_N"] == -8.0
    e = s["filters"]["racbf"]
    for key in ("violations", "min_margin_N", "constrained_mean_margin_N", "force_rmse_N",
                "infeasible_steps", "episodes", "max_violation_N"):
        assert key in e
    for key in ("filter_time_us", "step_time_us"):
        assert set(e[key]) == {"median", "p99"}
    tr = np.load(out / "racbf" / "trajectory.npz")
    for key in ("t", "f_true", "f_meas", "f_des", "u_nom", "u_safe", "margin", "feasible",
                "theta_hat"):
        assert key in tr.files
    assert len(tr["t"]) == 2000 and tr["theta_hat"].shape == (2000, 2)
    np.testing.assert_allclose(tr["margin"], tr["f_true"] + 8.0)
    assert e["violations"] == int(np.sum(tr["f_true"] < -8.0))
    assert (out / "racbf" / "force.png").stat().st_size > 1000


@pytest.mark.parametrize("override, needle", [
    ("arm.plane.normal=[0.0, 0.0, 0.0]", "arm.plane.normal has zero length"),
    ("arm.plane.point=[0.0, 0.0, 0.02]", "arm.plane"),
    ("f_limit=8.0", "f_limit"),
    ("panda.frame=\"panda_hand_tcpp\"", "did you mean 'panda_hand_tcp'"),
    ("arm.q0=[0.0, 0.2, 0.0, 0.5, 0.0, 2.4, 0.785]", "arm.q0[3]"),
])
def test_bad_arm_scenario_fails_before_simulating(override, needle, tmp_path):
    out = tmp_path / "out"
    r = cli("compare", "panda_case2", "--set", override, "--out", str(out))
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert not out.exists()


def test_replay_of_point_mass_trajectory_is_refused(tmp_path):
    out = tmp_path / "pm"
    assert cli("run", "paper_case1", "--filter", "cbf", "--out", str(out),
               "--set", "sim.duration=0.5").returncode == 0
    r = cli("replay", str(out / "cbf" / "trajectory.npz"), "--out", str(tmp_path / "x.html"))
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "no arm joints" in lines[0], r.stderr
    assert not (tmp_path / "x.html").exists()


def test_replay_of_arm_trajectory_writes_a_page(tmp_path):
    out = tmp_path / "arm"
    r = cli("run", "panda_case2", "--filter", "cbf", "--out", str(out), "--set", "sim.duration=0.4",
            "--set", "replay.enabled=false")
    assert r.returncode == 0, r.stderr
    assert not (out / "cbf" / "replay.html").exists()
    page = tmp_path / "cbf.html"
    r = cli("replay", str(out / "cbf" / "trajectory.npz"), "--out", str(page))
    assert r.returncode == 0, r.stderr
    text = page.read_text()
    assert page.stat().st_size > 1_000_000 and "<script" in text
    assert "<script src" not in text and 'src="http' not in text  # self-contained
    r = cli("replay", str(out / "cbf" / "trajectory.npz"), "--out", str(tmp_path / "cbf.png"))
    assert r.returncode == 2 and "give a .html path" in r.stderr
    # an existing page is never overwritten without --force
    page.write_text("my page")
    r = cli("replay", str(out / "cbf" / "trajectory.npz"), "--out", str(page))
    assert r.returncode == 2 and "exists: give a new file, or --force" in r.stderr
    assert page.read_text() == "my page"
    r = cli("replay", str(out / "cbf" / "trajectory.npz"), "--out", str(page), "--force")
    assert r.returncode == 0 and page.stat().st_size > 1_000_000


def test_summary_carries_the_run_record(tmp_path):
    out = tmp_path / "o"
    assert main(["run", "paper_case1", "--filter", "cbf", "--set", "sim.duration=0.2", "--set",
                 "contact.true.k=1100", "--out", str(out)]) == 0
    rec = json.loads((out / "summary.json").read_text())["record"]
    assert rec["overrides"] == ["sim.duration=0.2", "contact.true.k=1100"]
    assert rec["command"][:3] == ["robot-safety", "run", "paper_case1"]
    assert rec["config"]["contact"]["true"]["k"] == 1100.0  # the resolved config, not the file
    assert rec["config"]["sim"]["duration"] == 0.2
    for dist in ("robot_safety", "numpy", "scipy", "pin", "proxsuite", "clarabel", "cvxpy",
                 "meshcat"):
        assert rec["versions"][dist], dist
    assert rec["duration_s"] > 0 and rec["started"] and rec["platform"]
    page = (out / "report.html").read_text()
    assert "contact.true.k=1100" in page


@pytest.mark.parametrize("kind", ["file", "dangling"])
def test_unusable_out_folder_is_bad_input_before_any_work(tmp_path, kind):
    out = tmp_path / "out"
    if kind == "file":
        out.write_text("not a folder")
    else:
        out.symlink_to(tmp_path / "missing")
    r = cli("run", "paper_case1", "--set", "sim.duration=600", "--out", str(out))
    assert r.returncode == 2, r.stderr
    assert "--out" in r.stderr.strip().splitlines()[-1] and "Traceback" not in r.stderr


def test_version_and_verbose_anywhere():
    r = cli("--version")
    assert r.returncode == 0 and r.stdout.startswith("robot-safety ")
    assert cli("list", "-v").returncode == 0


def test_scenario_name_cannot_leave_runs(tmp_path):
    from robot_safety.config import load_config
    from robot_safety.runner import default_out_dir

    cfg = load_config("paper_case1", ['scenario="../../../escaped"'])
    out = default_out_dir(cfg)
    assert out.parent.name == "runs" and ".." not in out.parts and "/" not in out.name


def test_a_used_out_folder_is_refused_unless_forced(tmp_path):
    out = tmp_path / "o"
    args = ["run", "paper_case1", "--filter", "cbf", "--set", "sim.duration=0.1", "--out",
            str(out)]
    assert main(args) == 0
    marker = json.loads((out / ".robot-safety").read_text())
    assert marker["written_by"] == "robot-safety" and marker["command"][:2] == ["robot-safety",
                                                                              "run"]
    # an earlier filter's outputs, and the user's own files beside and inside them
    (out / "racbf").mkdir()
    (out / "racbf" / "trajectory.npz").write_bytes(b"old")
    (out / "racbf" / "mine.txt").write_text("mine")
    (out / "notes.txt").write_text("notes")
    (out / "thesis").mkdir()
    (out / "thesis" / "ch1.tex").write_text("chapter")
    (out / ".summary.json.abc.tmp").write_text("{")  # a write cut short
    r = cli(*args)
    assert r.returncode == 2 and "is not empty" in r.stderr and "--force" in r.stderr
    assert main([*args, "--seed", "4", "--force"]) == 0
    assert json.loads((out / "summary.json").read_text())["seed"] == 4
    # only robot-safety's outputs went: nothing of the earlier run is left to mix ...
    assert not (out / "racbf" / "trajectory.npz").exists()
    assert not (out / ".summary.json.abc.tmp").exists()
    # ... and nothing else was touched
    assert (out / "racbf" / "mine.txt").read_text() == "mine"
    assert (out / "notes.txt").read_text() == "notes"
    assert (out / "thesis" / "ch1.tex").read_text() == "chapter"
    # a folder of the user's where an output file goes: refused before any work
    (out / "report.html").unlink()
    (out / "report.html").mkdir()
    r = cli(*args, "--force")
    assert r.returncode == 2 and "a folder where robot-safety writes a file" in r.stderr
    assert (out / "report.html").is_dir()


def one_line_error(r):
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    return lines[0]


def test_force_never_clears_a_folder_robot_safety_did_not_make(tmp_path):
    user = tmp_path / "user"
    (user / "Documents").mkdir(parents=True)
    (user / ".ssh").mkdir()
    (user / ".ssh" / "id_rsa").write_text("key")
    (user / "summary.json").write_text("{}")  # even a name robot-safety writes
    r = cli("run", "paper_case1", "--filter", "cbf", "--set", "sim.duration=0.1", "--out",
            str(user), "--force")
    assert "no .robot-safety marker" in one_line_error(r)
    assert sorted(p.name for p in user.iterdir()) == [".ssh", "Documents", "summary.json"]
    assert (user / ".ssh" / "id_rsa").read_text() == "key"


def test_force_never_clears_home_the_current_folder_the_config_or_through_a_link(tmp_path):
    def marked(path):
        path.mkdir(parents=True)
        assert main(["run", "paper_case1", "--filter", "cbf", "--set", "sim.duration=0.05",
                     "--out", str(path), "--force"]) == 0
        (path / "keep.txt").write_text("keep")
        return path

    def run(out, cwd=None, env=None, config="paper_case1"):
        return subprocess.run([sys.executable, "-m", "robot_safety", "run", config, "--filter",
                               "cbf", "--set", "sim.duration=0.05", "--out", str(out),
                               "--force"], capture_output=True, text=True, cwd=cwd, env=env,
                              timeout=300)

    import os

    here = marked(tmp_path / "here")
    assert "the current folder" in one_line_error(run(".", cwd=here))
    home = marked(tmp_path / "home")
    assert "your home folder" in one_line_error(run(home, env={**os.environ, "HOME": str(home)}))
    above = marked(tmp_path / "above")
    (above / "me").mkdir()
    assert "a folder above your home" in one_line_error(
        run(above, env={**os.environ, "HOME": str(above / "me")}))
    with_config = marked(tmp_path / "with_config")
    config = with_config / "mine.toml"
    config.write_text('plant = "point_mass"\n')
    assert "holds the config being run" in one_line_error(run(with_config, config=config))
    target = marked(tmp_path / "target")
    (tmp_path / "link").symlink_to(target)
    assert "symbolic link" in one_line_error(run(tmp_path / "link"))
    for folder in (here, home, above, with_config, target):
        assert (folder / "keep.txt").read_text() == "keep"
        assert (folder / "summary.json").is_file() and (folder / "cbf").is_dir()
    assert config.is_file()


def test_force_on_a_folder_it_cannot_clear_is_one_line_exit_2(tmp_path, monkeypatch, capsys):
    import errno
    import pathlib

    out = tmp_path / "o"
    args = ["run", "paper_case1", "--filter", "cbf", "--set", "sim.duration=0.05", "--out",
            str(out)]
    assert main(args) == 0
    capsys.readouterr()

    def refuse(self, missing_ok=False):  # a read-only folder (root ignores chmod)
        raise PermissionError(errno.EACCES, "Permission denied", str(self))

    monkeypatch.setattr(pathlib.Path, "unlink", refuse)
    assert main([*args, "--force"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot remove" in err[0] and "read-only" in err[0], err


def test_over_long_names_are_one_short_line(tmp_path):
    long_out = tmp_path / ("x" * 5000)
    line = one_line_error(cli("run", "paper_case1", "--out", str(long_out)))
    assert "too long" in line and len(line) < 300
    line = one_line_error(cli("run", "paper_case1", "--set", f'scenario="{"s" * 5000}"',
                              "--out", str(tmp_path / "o")))
    assert line.startswith("robot-safety: error: scenario:") and len(line) < 300
    assert not (tmp_path / "o").exists()


def test_force_waits_for_the_lock_before_touching_a_folder_a_compare_writes(tmp_path):
    """A second command with --force on a folder a running compare writes is refused before
    it reads, clears or writes anything; the compare finishes with every output."""
    import time

    out = tmp_path / "f1"
    compare = subprocess.Popen([sys.executable, "-m", "robot_safety", "compare", "paper_case2",
                                "--filters", "none,cbf,racbf", "--jobs", "1", "--set",
                                "sim.duration=15", "--set", "learning.max_episodes=1", "--out",
                                str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    try:
        deadline = time.monotonic() + 120
        while not (out / "none" / "trajectory.npz").exists():  # it is writing the folder
            assert compare.poll() is None and time.monotonic() < deadline, compare.stderr.read()
            time.sleep(0.05)
        r = cli("run", "paper_case2", "--filter", "cbf", "--set", "sim.duration=0.1", "--out",
                str(out), "--force")
        running = compare.poll() is None
    finally:
        _, err = compare.communicate(timeout=300)
    assert running, "the compare ended before the second command: lengthen it"
    assert "being written by another run" in one_line_error(r)
    assert compare.returncode == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["filters"]) == ["none", "cbf", "racbf"]
    for name in ("none", "cbf", "racbf"):
        assert (out / name / "trajectory.npz").is_file()


def test_a_second_writer_is_refused(tmp_path):
    from robot_safety.config import load_config
    from robot_safety.errors import InputError
    from robot_safety.runner import locked_out_dir, run_scenario

    out = tmp_path / "o"
    with locked_out_dir(out):
        with pytest.raises(InputError, match="being written by another run"):
            run_scenario(load_config("paper_case1", ["sim.duration=0.1"]), ["cbf"], out)
    assert not any(out.iterdir())  # the lock is gone with its holder


def test_sigterm_keeps_the_finished_filters_and_says_interrupted(tmp_path):
    """SIGTERM once 'none' is written and while gpracbf still has episodes to run (its own
    progress lines say so: ten episodes of 3 s, its data cap above them): exit 130, 'none'
    kept, gpracbf absent, the report says INTERRUPTED, no temporary file or process left."""
    import signal
    import time

    from _procs import read_until, session_processes

    out = tmp_path / "o"
    p = subprocess.Popen([sys.executable, "-m", "robot_safety", "compare", "paper_case2",
                          "--filters", "none,gpracbf", "--set", "sim.duration=3", "--set",
                          "learning.min_episodes=10", "--set", "learning.max_episodes=10",
                          "--set", "gp.max_points=1000", "--out", str(out), "--jobs", "2"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    try:
        # the readiness signal: none's result line, printed once summary.json holds it
        lines = read_until(p, r"\] none: violations \d+", timeout=300)
    except AssertionError:
        p.kill()
        raise
    episodes = [int(m.group(1)) for line in lines
                for m in [re.search(r"\] gpracbf: episode (\d+), step", line)] if m]
    assert not any("] gpracbf: violations" in line for line in lines), lines
    assert episodes and max(episodes) < 10, lines  # gpracbf has at least one episode to go
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and list(summary["filters"]) == ["none"]
    assert "INTERRUPTED" in (out / "report.html").read_text()
    leftovers = [q.name for q in out.rglob(".*") if q.name != ".robot-safety"]
    assert leftovers == [], leftovers  # no temporary files, no lock (the marker stays)
    assert "Traceback" not in err
    # the worker processes ended with it (Python's resource tracker may take a moment)
    for _ in range(50):
        if not session_processes(p.pid):
            break
        time.sleep(0.1)
    assert session_processes(p.pid) == []


def test_a_full_disk_is_one_line_exit_1_and_nothing_half_written(tmp_path, monkeypatch, capsys):
    import errno

    import robot_safety.fileio as fileio

    real = fileio.write_atomic

    def full(path, write):  # the disk fills up while the trajectory is being written
        def failing(tmp):
            write(tmp)
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real(path, failing if str(path).endswith(".npz") else write)

    monkeypatch.setattr(fileio, "write_atomic", full)
    monkeypatch.setattr("robot_safety.output.write_atomic", full)
    code = main(["run", "paper_case1", "--filter", "cbf", "--set", "sim.duration=0.1", "--out",
                 str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and "No space left on device" in err[-1] and "Traceback" not in "\n".join(err)
    assert not [p for p in (tmp_path / "o").rglob("*.tmp")]  # the partial file was removed
    assert not (tmp_path / "o" / "cbf" / "trajectory.npz").exists()


def test_every_subcommand_takes_quiet_and_log_level():
    from robot_safety.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, sp in sub.choices.items():
        flags = {s for a in sp._actions for s in a.option_strings}
        assert {"-q", "--quiet", "-v", "--verbose", "--log-level"} <= flags, name
    args = parser.parse_args(["-q", "list"])  # before the subcommand, or after it
    assert args.quiet is True
    args = parser.parse_args(["list", "--log-level", "debug"])
    assert args.log_level == "debug" and not args.quiet


@pytest.mark.parametrize("flags, progress", [
    ([], True), (["-v"], True), (["--log-level", "info"], True),
    (["--log-level", "warning"], False), (["-q"], False), (["--log-level", "error"], False)])
def test_progress_lines_follow_the_log_level(tmp_path, flags, progress):
    """Progress lines (and the header line saying what runs) are shown by default and down
    to info; -q leaves only the result."""
    r = cli("compare", "paper_case1", "--filters", "none,cbf", "--jobs", "1", "--set",
            "sim.duration=0.3", "--out", str(tmp_path / "o"), *flags)
    assert r.returncode == 0, r.stderr
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    steps = [line for line in lines if "step 300/300" in line]
    assert bool(steps) == progress, r.stderr
    if progress:  # the time left for the whole compare, not only the episode
        assert all("; compare " in line and " left" in line for line in steps), steps
    if flags in (["-q"], ["--log-level", "error"]):
        assert lines == [], r.stderr
    assert r.stdout.startswith("paper_case1 (point_mass") == progress, r.stdout
    assert "filter  status" in r.stdout and "wrote " in r.stdout.splitlines()[-1]


def test_quiet_and_verbose_together_are_refused():
    r = cli("list", "-q", "-v")
    assert r.returncode == 2
    assert r.stderr.strip() == ("robot-safety: error: -v and -q: give one of -v, -q and "
                                "--log-level")


def test_the_time_left_covers_every_filter_and_every_episode():
    """RunEta reads the loop's own step lines; a learning filter counts its remaining
    episodes, from the fewest it may run to the most; finished filters count nothing."""
    from robot_safety.config import load_config
    from robot_safety.loop import step_progress
    from robot_safety.runner import STEP_LINE, RunEta, format_duration

    cfg = load_config("paper_case2", ["sim.duration=1", "learning.min_episodes=3",
                                      "learning.max_episodes=5"])
    n = cfg.sim.n_steps
    assert n == 1000
    line = step_progress("gpracbf", 1, 250, n, 0.25)  # episode 2, 1000 steps/s
    found = STEP_LINE.match(line)
    assert found and (found["name"], found["episode"], found["step"], found["steps"],
                      found["rate"]) == ("gpracbf", "2", "250", "1000", "1,000")
    seen: list[str] = []
    eta = RunEta(cfg, ["cbf", "gpracbf"], 1, seen.append)
    eta(line)
    # gpracbf: 750 steps of episode 2, then episode 3 (fewest) or 3 to 5 (most); cbf, not
    # started, one episode at the only rate known: 1000 steps/s
    lo, hi = eta.left()
    assert lo == pytest.approx((750 + 1000 + 1000) / 1000.0)
    assert hi == pytest.approx((750 + 3 * 1000 + 1000) / 1000.0)
    assert seen[-1] == line + "; compare 0/2 done, ~3 s to 5 s left"
    eta(step_progress("cbf", 0, 500, n, 0.25))  # cbf at 2000 steps/s
    assert eta.left() == (pytest.approx(1.75 + 0.25), pytest.approx(3.75 + 0.25))
    eta.finish("cbf")
    eta.after.clear()  # (the time its outputs took, counted for the others: none here)
    assert eta.left() == (pytest.approx(1.75), pytest.approx(3.75))
    eta("cbf: violations 0, min margin 1.000 N, episodes 1")
    assert seen[-1].endswith("; compare 1/2 done, ~2 s to 4 s left")
    eta("gpracbf: episode 2 complete; GP points 80")  # other lines pass unchanged
    assert seen[-1] == "gpracbf: episode 2 complete; GP points 80"
    # two processes: the filters share them, the longest running one bounds it from below
    eta2 = RunEta(cfg, ["cbf", "gpracbf"], 2, seen.append)
    eta2(line)
    assert eta2.left()[1] == pytest.approx(max(3.75, (3.75 + 1.0) / 2))
    assert [format_duration(t) for t in (0.2, 42.4, 185, 7300)] == [
        "<1 s", "42 s", "3 min 05 s", "2 h 01 min"]
