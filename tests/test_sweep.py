"""Monte Carlo sweeps: DIST parsing, deterministic sampling, Clopper-Pearson, resume on Ray."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binom

from robot_safety.errors import ConfigError, InputError
from robot_safety.sweep import (
    Study,
    clopper_pearson,
    parse_dist,
    parse_vary,
    run_sweep,
    sample_run,
    statistics,
    validate_study,
)


def study(**kw):
    base = dict(config="paper_case2", overrides=("sim.duration=0.4",),
                vary=(("contact.true.n", "uniform(0.9, 1.5)"),
                      ("contact.true.k", "loguniform(800, 1500)")),
                filters=("cbf", "racbf"), seed=1, runs=6)
    base.update(kw)
    return Study(**base)


@pytest.mark.parametrize("text, kind, args", [
    ("uniform(0.9,1.5)", "uniform", (0.9, 1.5)), (" loguniform( 1e2 , 1e4 ) ", "loguniform",
                                                  (100.0, 10000.0)),
    ("normal(1.2, 0.1)", "normal", (1.2, 0.1)), ("choice(1, 2.5, 3)", "choice", (1.0, 2.5, 3.0)),
])
def test_dists_parse(text, kind, args):
    d = parse_dist(text)
    assert d.kind == kind and d.args == pytest.approx(args)
    assert parse_dist(str(d)) == d  # printed form parses back


@pytest.mark.parametrize("text, message", [
    ("gauss(1,2)", "not a distribution"), ("uniform(2,1)", "needs a < b"),
    ("uniform(1)", "takes 2 numbers"), ("loguniform(0,1)", "needs a > 0"),
    ("normal(1,0)", "needs sigma > 0"), ("choice()", "at least one value"),
    ("uniform(a,b)", "needs numbers"), ("uniform(1,inf)", "finite numbers"),
])
def test_bad_dists_are_refused(text, message):
    with pytest.raises(ConfigError, match=message):
        parse_dist(text, "contact.true.n")


def test_vary_items_and_keys_are_checked():
    assert list(parse_vary(["a.b=uniform(0,1)", "c=choice(1,2)"])) == ["a.b", "c"]
    with pytest.raises(ConfigError, match="expected KEY=DIST"):
        parse_vary(["uniform(0,1)"])
    with pytest.raises(ConfigError, match="given twice"):
        parse_vary(["a=uniform(0,1)", "a=uniform(0,2)"])
    with pytest.raises(ConfigError, match="not a numeric config key"):
        validate_study(study(vary=(("contact.true.law", "uniform(0,1)"),)))
    # a bounded DIST is refused by its ends, whatever the runs draw ...
    with pytest.raises(ConfigError, match=r"uniform\(0.9, 5\) reaches 5, .*must be <= 3.0"):
        validate_study(study(vary=(("contact.true.n", "uniform(0.9, 5)"),), runs=2))
    # ... an unbounded one by the run that leaves the range
    with pytest.raises(ConfigError, match=r"run \d+ samples .*must be <= 3.0"):
        validate_study(study(vary=(("contact.true.n", "normal(2.5, 1)"),), runs=20))
    with pytest.raises(ConfigError, match="given twice"):
        validate_study(study(filters=("cbf", "cbf")))


def test_a_list_item_can_be_varied():
    s = study(config="panda_case2", overrides=(),
              vary=(("arm.plane.normal[0]", "uniform(-0.3, 0.3)"),), runs=3)
    validate_study(s)
    from robot_safety.sweep import run_config

    for i in range(3):
        values, _ = sample_run(s, i)
        assert run_config(s, values).arm.plane.normal == [values["arm.plane.normal[0]"], 0.0, 1.0]
    with pytest.raises(ConfigError, match="not a numeric config key"):
        validate_study(study(vary=(("arm.plane.normal[3]", "uniform(0, 1)"),)))


def test_bundled_studies_are_valid():
    from robot_safety.config import load_config

    studies = {}
    for name, runs in (("surfaces_1d", 200), ("surfaces_arm", 72), ("baselines", 600),
                       ("baselines_arm", 216), ("surfaces_mujoco", 72)):
        cfg = load_config(name)
        vary = parse_vary(cfg.sweep.vary)
        assert cfg.sweep.runs == runs and len(vary) >= 4
        studies[name] = Study(name, (), tuple((k, str(d)) for k, d in vary.items()),
                              tuple(cfg.filters), cfg.sweep.seed, cfg.sweep.runs)
        validate_study(studies[name])
    # the baselines' studies draw the same parts as the surfaces' in the runs they share (their
    # certified filters run there): the same values and noise seed, the margins added
    for base, surfaces, shared in (("baselines", "surfaces_1d", 200),
                                   ("baselines_arm", "surfaces_arm", 72)):
        for i in (0, 1, shared - 1):
            v_base, seed_base = sample_run(studies[base], i)
            v_surf, seed_surf = sample_run(studies[surfaces], i)
            assert seed_base == seed_surf
            assert {k: v for k, v in v_base.items() if not k.startswith("baselines.")} == v_surf


def test_sampling_depends_on_seed_and_run_only():
    s = study()
    runs = [sample_run(s, i) for i in range(50)]
    assert runs == [sample_run(s, i) for i in range(50)]  # recomputable alone, in any order
    assert sample_run(s, 7) == sample_run(study(runs=500, filters=("none",)), 7)
    assert len({r[1] for r in runs}) == 50  # a noise seed per run
    n = np.array([r[0]["contact.true.n"] for r in runs])
    k = np.array([r[0]["contact.true.k"] for r in runs])
    assert n.min() >= 0.9 and n.max() <= 1.5 and k.min() >= 800 and k.max() <= 1500
    # adding a varied key does not move the others
    more = study(vary=(*s.vary, ("contact.true.b", "normal(20, 2)")))
    assert [sample_run(more, i)[0]["contact.true.n"] for i in range(50)] == list(n)
    assert sample_run(study(seed=2), 3) != sample_run(s, 3)
    # integer keys get integers
    ints = study(vary=(("learning.max_episodes", "uniform(2, 6)"),))
    assert all(isinstance(sample_run(ints, i)[0]["learning.max_episodes"], int)
               for i in range(10))


@pytest.mark.parametrize("k, n", [(0, 4), (0, 200), (3, 24), (12, 24), (24, 24), (1, 1)])
def test_clopper_pearson_against_the_binomial_tails(k, n):
    lo, hi = clopper_pearson(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    # the exact interval: each bound puts 2.5 % in the binomial tail beyond the count
    if k > 0:
        assert binom.sf(k - 1, n, lo) == pytest.approx(0.025, rel=1e-6)
    else:
        assert lo == 0.0
    if k < n:
        assert binom.cdf(k, n, hi) == pytest.approx(0.025, rel=1e-6)
    else:
        assert hi == 1.0
    if k == 0:
        assert hi == pytest.approx(1.0 - 0.025 ** (1.0 / n))  # closed form


def test_statistics_count_the_rows():
    s = study(filters=("cbf",))
    rows = [{"run": i, "filter": "cbf", "completed": "True", "diverged": "False",
             "violations_all_episodes": v, "max_violation_all_episodes_N": m,
             "constrained_mean_margin_N": c}
            for i, (v, m, c) in enumerate([(0, 0.0, 1.0), (5, 0.3, -0.1), (0, 0.0, 0.5)])]
    out = statistics(rows, s)["filters"]["cbf"]
    assert out["runs"] == 3 and out["violating_runs"] == 1
    assert out["p_violation"] == pytest.approx(1 / 3)
    assert out["p_violation_ci95"] == list(clopper_pearson(1, 3))
    assert out["max_violation_all_episodes_N"]["100"] == 0.3
    assert out["constrained_mean_margin_N"]["50"] == 0.5


def test_rows_past_the_study_runs_are_not_counted():
    s = study(filters=("cbf",), runs=2)
    rows = [{"run": i, "filter": "cbf", "completed": "True", "diverged": "False",
             "violations_all_episodes": 1, "max_violation_all_episodes_N": 0.2,
             "constrained_mean_margin_N": 0.1} for i in range(3)]
    assert statistics(rows, s)["filters"]["cbf"]["runs"] == 2


def test_statistics_per_value_of_a_choice_key():
    s = study(filters=("clip",), vary=(("baselines.clip_margin", "choice(0.1, 0.5, 1)"),),
              runs=4)
    rows = [{"run": i, "filter": "clip", "completed": "True", "diverged": "False",
             "baselines.clip_margin": m, "violations_all_episodes": v,
             "max_violation_all_episodes_N": 0.1 * v, "constrained_mean_margin_N": m}
            for i, (m, v) in enumerate([("0.1", 2), ("0.1", 0), ("1.0", 0), ("0.1", 1)])]
    out = statistics(rows, s)["filters"]["clip"]
    assert out["runs"] == 4 and out["violating_runs"] == 2
    by = out["by_choice"]["baselines.clip_margin"]
    assert list(by) == ["0.1", "0.5", "1"]
    assert (by["0.1"]["runs"], by["0.1"]["violating_runs"]) == (3, 2)
    assert by["0.1"]["p_violation_ci95"] == list(clopper_pearson(2, 3))
    assert by["0.5"]["runs"] == 0 and by["0.5"]["p_violation"] is None
    assert (by["1"]["runs"], by["1"]["violating_runs"]) == (1, 0)
    assert by["1"]["constrained_mean_margin_N"]["50"] == 1.0
    assert "by_choice" not in statistics(rows, study(filters=("clip",)))["filters"]["clip"]


@pytest.mark.parametrize("ci, css", [((0.0, 0.018), "ok"), ((0.0, 0.071), "inc"),
                                     ((0.03, 0.2), "inc"), ((0.051, 0.3), "bad"),
                                     ((0.0, 0.05), "ok")])
def test_verdict_against_delta(ci, css):
    from robot_safety.sweep.report import verdict

    assert verdict(ci)[0] == css


def _rows(path):
    with (path / "runs.csv").open(newline="") as fh:
        return list(csv.DictReader(fh))


def test_a_sweep_on_ray_resumes_to_the_same_result(tmp_path):
    ray = pytest.importorskip("ray")
    s = study()
    whole = run_sweep(s, tmp_path / "whole", workers=2)
    rows = _rows(tmp_path / "whole")
    assert len(rows) == 12 and {(r["run"], r["filter"]) for r in rows} == {
        (str(i), f) for i in range(6) for f in ("cbf", "racbf")}
    assert not ray.is_initialized()  # the sweep stopped the Ray it started
    for name, entry in whole["filters"].items():
        mine = [r for r in rows if r["filter"] == name]
        k = sum(int(r["violations_all_episodes"]) > 0 for r in mine)
        assert entry["runs"] == len(mine) == 6 and entry["violating_runs"] == k
        assert entry["p_violation_ci95"] == pytest.approx(list(clopper_pearson(k, 6)))
    # the report page shows sweep.json's counts and intervals, and its plots are PNGs
    page = (tmp_path / "whole" / "sweep_report.html").read_text()
    for name, entry in whole["filters"].items():
        lo, hi = entry["p_violation_ci95"]
        row = re.search(rf'<td class="name">{name}<span.*?</tr>', page).group(0)
        cells = re.findall(r"<td>([^<]*)</td>", row)
        assert cells[:5] == [str(entry["runs"]), str(entry["valid_runs"]),
                             str(entry["violating_runs"]), f"{entry['p_violation']:.3f}",
                             f"[{lo:.3f}, {hi:.3f}]"]
    assert page.count("data:image/png;base64,") == 3
    # which machine ran each row: the host name, from inside the Ray task
    import socket

    assert {r["node"] for r in rows} == {socket.gethostname()}
    assert f"<dt>node</dt><dd>{socket.gethostname()}</dd>" in page
    for png in ("p_violation.png", "vs_parameters.png", "distributions.png"):
        assert (tmp_path / "whole" / "plots" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the sampled values in the file are the study's
    for r in rows:
        values, seed = sample_run(s, int(r["run"]))
        assert float(r["contact.true.n"]) == values["contact.true.n"] and int(r["seed"]) == seed

    # interrupted after 4 rows (as Ctrl-C would), then the same command again
    seen = []

    def interrupt(row):
        seen.append(row)
        if len(seen) == 4:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(s, tmp_path / "resumed", workers=2, on_row=interrupt)
    assert not ray.is_initialized()
    assert len(_rows(tmp_path / "resumed")) == 4
    resumed = run_sweep(s, tmp_path / "resumed", workers=2)
    rows2 = _rows(tmp_path / "resumed")
    assert len(rows2) == 12 and len({(r["run"], r["filter"]) for r in rows2}) == 12
    assert resumed == whole
    assert json.loads((tmp_path / "resumed" / "sweep.json").read_text()) == \
        json.loads((tmp_path / "whole" / "sweep.json").read_text())
    # another study in the same folder is refused before anything runs
    with pytest.raises(InputError, match="holds another study"):
        run_sweep(study(seed=9), tmp_path / "resumed")


def test_cli_bad_dist_is_one_line_exit_2(tmp_path):
    r = subprocess.run([sys.executable, "-m", "robot_safety", "sweep", "paper_case2", "--runs",
                        "3", "--vary", "contact.true.n=uniform(1.5,0.9)", "--out",
                        str(tmp_path / "s")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "robot-safety: error: --vary contact.true.n: uniform(a, b) needs a < b, got 1.5,0.9"]
    assert not (tmp_path / "s").exists()


@pytest.mark.slow
def test_a_sweep_joins_a_running_cluster(tmp_path):
    """``--address``: a head started with ``ray start --head`` (token authentication, as Ray
    2.6x requires) runs the tasks; the command leaves the cluster running, the test stops it."""
    pytest.importorskip("ray")
    import os
    import secrets
    import shutil
    import signal
    import socket
    import tempfile
    import time

    from _procs import session_processes

    ray_cli = shutil.which("ray") or str(Path(sys.executable).with_name("ray"))
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    env = {**os.environ, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(16)}
    # a short folder: Ray's socket paths must fit the 107 bytes of a Unix socket name
    ray_dir = tempfile.mkdtemp(prefix="rs-ray-", dir="/tmp")
    head = subprocess.Popen(
        [ray_cli, "start", "--head", "--block", f"--port={port}", "--num-cpus=2",
         "--include-dashboard=false", "--node-ip-address=127.0.0.1", f"--temp-dir={ray_dir}"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        address = f"127.0.0.1:{port}"
        deadline = time.monotonic() + 90
        while subprocess.run([ray_cli, "status", f"--address={address}"], env=env,
                             capture_output=True).returncode != 0:
            assert head.poll() is None, "ray start --head exited"
            assert time.monotonic() < deadline, "the head did not come up in 90 s"
            time.sleep(1.0)
        out = tmp_path / "study"
        r = subprocess.run([sys.executable, "-m", "robot_safety", "sweep", "paper_case2",
                            "--filters", "cbf", "--runs", "3", "--seed", "2", "--set",
                            "sim.duration=0.3", "--out", str(out), "--address", address],
                           env=env, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        rows = _rows(out)
        assert sorted(int(row["run"]) for row in rows) == [0, 1, 2]
        assert json.loads((out / "sweep.json").read_text())["filters"]["cbf"]["runs"] == 3
        assert head.poll() is None  # the command did not stop a cluster it did not start
    finally:
        # the cluster's processes share the head's session: end them all, then the folder
        head.kill()  # not SIGTERM: it would wait 30 s to drain a node that is going anyway
        head.wait()
        for sig in (signal.SIGTERM, signal.SIGKILL):
            for _ in range(100):
                if not session_processes(head.pid):
                    break
                try:
                    os.killpg(head.pid, sig)
                except ProcessLookupError:
                    break
                time.sleep(0.1)
        shutil.rmtree(ray_dir, ignore_errors=True)
    assert session_processes(head.pid) == []


def test_runs_that_never_touched_are_counted_apart(tmp_path):
    from robot_safety.sweep.report import render_sweep_report

    s = study(filters=("acbf",), runs=3, vary=(("contact.true.n", "uniform(0.9, 1.5)"),))
    rows = [{"run": i, "filter": "acbf", "completed": "True", "diverged": "False",
             "violations_all_episodes": 0, "max_violation_all_episodes_N": 0.0,
             "constrained_mean_margin_N": 8.0, "status": "no-contact" if i else "safe",
             "contact.true.n": 1.0 + 0.1 * i, "time_s": 0.1} for i in range(3)]
    stats = statistics(rows, s)
    entry = stats["filters"]["acbf"]
    assert entry["no_contact_runs"] == entry["invalid_runs"] == 2
    assert entry["violating_runs"] == 0 and entry["valid_runs"] == 1
    # the interval is over the one valid run, and the definition says so
    assert entry["p_violation_ci95"] == list(clopper_pearson(0, 1))
    assert "valid runs only" in stats["definition"]
    page = render_sweep_report(json.loads(json.dumps(stats)), rows, tmp_path)
    assert "2 of 3 runs never pressed" in page and "badge ok" not in page


def test_an_all_diverged_study_is_never_said_to_meet_the_claim(tmp_path):
    """80 diverged runs (a dead force sensor) are no evidence of safety: no valid run, no
    interval, no "meets", and the badge says what happened."""
    from robot_safety.sweep.report import render_sweep_report

    s = study(filters=("cbf", "racbf"), runs=80, vary=())
    rows = [{"run": i, "filter": f, "completed": "False", "diverged": "True",
             "violations_all_episodes": 0, "max_violation_all_episodes_N": 0.0,
             "constrained_mean_margin_N": "nan", "status": "diverged", "time_s": 0.1}
            for i in range(80) for f in ("cbf", "racbf")]
    # one filter all diverged, the other with one good run among them
    rows = [r if not (r["filter"] == "racbf" and r["run"] == 0) else
            {**r, "diverged": "False", "completed": "True", "status": "safe"} for r in rows]
    stats = statistics(rows, s)
    cbf, racbf = stats["filters"]["cbf"], stats["filters"]["racbf"]
    assert cbf["diverged_runs"] == 80 and cbf["valid_runs"] == 0 and cbf["violating_runs"] == 0
    assert cbf["p_violation"] is None and cbf["p_violation_ci95"] == [0.0, 1.0]
    assert racbf["valid_runs"] == 1 and racbf["diverged_runs"] == 79
    page = render_sweep_report(json.loads(json.dumps(stats)), rows, tmp_path)
    assert "meets" not in page.split("<tbody>")[1].split("</tbody>")[0]
    assert "no verdict: no valid run; 80 of 80 runs diverged" in page
    assert "79 of 80 runs diverged" in page


def test_cli_summary_line_counts_the_runs_that_never_touched(tmp_path):
    """aCBF on the noise-free 1-D plant never presses: 0 violations must not read as safe."""
    pytest.importorskip("ray")
    r = subprocess.run([sys.executable, "-m", "robot_safety", "sweep", "paper_case2",
                        "--filters", "acbf", "--runs", "2", "--set", "sim.duration=0.5",
                        "--workers", "1", "--out", str(tmp_path / "s")],
                       capture_output=True, text=True, timeout=300)
    # never pressing is no test: no valid run, no verdict, and the command says so (exit 1)
    assert r.returncode == 1, r.stderr
    line = next(x for x in r.stdout.splitlines() if x.strip().startswith("acbf"))
    assert "violating runs 0/0 valid (of 2)" in line and line.endswith("no contact 2"), line
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("robot-safety: error: acbf (no verdict") and "never pressed" in last


def test_a_second_sweep_into_a_busy_folder_is_refused_and_copies_count_once(tmp_path):
    from robot_safety.fileio import locked_out_dir
    from robot_safety.sweep import read_rows

    s = study(runs=1)
    out = tmp_path / "busy"
    with locked_out_dir(out):  # another sweep is writing it
        with pytest.raises(InputError, match="being written by another run"):
            run_sweep(s, out)
    assert not (out / "runs.csv").exists()
    # a runs.csv that holds a row twice (written before sweeps were locked out) counts it once
    out.joinpath("runs.csv").write_text(
        "run,filter,time_s,x\n0,cbf,0.1,a\n1,cbf,0.1,b\n0,cbf,0.1,a\n", encoding="utf-8")
    assert [(r["run"], r["x"]) for r in read_rows(out / "runs.csv")] == [("0", "a"), ("1", "b")]


def test_sigterm_interrupts_a_sweep_cleanly_and_it_resumes(tmp_path):
    """SIGTERM acts as Ctrl-C (Ray's own handler would exit with a stack dump): one line,
    exit 130, the finished rows kept, nothing of the local Ray left, and the rerun completes.

    Every row written prints one progress line "k/12 rows" (6 runs x 2 filters), after the
    row is on disk and before the stop is read: the rows kept are exactly the last k, and the
    rerun runs exactly the 12 - k others."""
    pytest.importorskip("ray")
    import signal
    import time

    from _procs import read_until, session_processes

    out = tmp_path / "s"
    runs, filters = 6, ("cbf", "gpracbf")
    total = runs * len(filters)
    cmd = [sys.executable, "-m", "robot_safety", "sweep", "paper_case2", "--filters",
           ",".join(filters), "--runs", str(runs), "--set", "sim.duration=2", "--workers", "1",
           "--out", str(out)]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    try:  # the readiness signal: the second row's progress line
        lines = read_until(p, rf"\] 2/{total} rows", timeout=300)
    except AssertionError:
        p.send_signal(signal.SIGTERM)
        p.communicate(timeout=120)
        raise
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert err.strip().splitlines()[-1].startswith("robot-safety: interrupted; the finished runs")
    assert "SIGTERM received" not in err and "Traceback" not in err
    counts = [int(m.group(1)) for line in [*lines, *err.splitlines()]
              for m in [re.search(rf"\] (\d+)/{total} rows", line)] if m]
    kept = len(_rows(out))
    assert counts == list(range(1, kept + 1)), counts  # one line per row, in order
    assert 2 <= kept < total, f"{kept} rows: the sweep ended before the signal; lengthen it"
    for _ in range(100):  # the local Ray ends with the command
        if not session_processes(p.pid):
            break
        time.sleep(0.1)
    assert session_processes(p.pid) == []
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert len(_rows(out)) == total and len({(x["run"], x["filter"]) for x in _rows(out)}) == total
    again = [int(m.group(1)) for m in re.finditer(rf"\] (\d+)/{total} rows", r.stderr)]
    assert again == list(range(kept + 1, total + 1)), again  # only the missing rows ran


def test_a_torn_runs_csv_resumes_to_the_same_sweep_json(tmp_path, capsys):
    """A kill in the middle of a row's write: the resume drops the partial line (saying so),
    counts a duplicated row once, runs the missing run again and ends with the uninterrupted
    study's sweep.json; a corrupt row is refused naming its line."""
    pytest.importorskip("ray")
    import shutil

    from robot_safety.sweep import read_rows

    s = study(filters=("cbf",), runs=3, vary=(("contact.true.n", "uniform(0.9, 1.5)"),))
    whole = run_sweep(s, tmp_path / "whole", workers=1)
    torn = tmp_path / "torn"
    shutil.copytree(tmp_path / "whole", torn)
    lines = (torn / "runs.csv").read_text(encoding="utf-8").splitlines(keepends=True)
    header, rows = lines[0], lines[1:]
    # row 1 twice (two writers before the lock), the last row cut in the middle of its write
    (torn / "runs.csv").write_text(header + rows[0] + rows[1] + rows[1] + rows[2][:17],
                                   encoding="utf-8")
    notices = []
    resumed = run_sweep(s, torn, workers=1, progress=notices.append)
    assert any("dropped a partial last line (line 5" in n for n in notices), notices
    assert resumed == whole
    assert json.loads((torn / "sweep.json").read_text()) == json.loads(
        (tmp_path / "whole" / "sweep.json").read_text())
    kept = (torn / "runs.csv").read_text(encoding="utf-8").splitlines()
    assert len(kept) == 5 and all(line.count(",") == header.count(",") for line in kept)
    # a corrupt row: one line naming it, before any work
    fields = kept[2].split(",")
    fields[0] = "cbf"  # the run index
    (torn / "runs.csv").write_text("\n".join([kept[0], kept[1], ",".join(fields), *kept[3:]])
                                   + "\n", encoding="utf-8")
    with pytest.raises(InputError, match=r"runs.csv line 3: run = 'cbf' is not an integer"):
        read_rows(torn / "runs.csv", s)
    # a runs.csv of 0.1.0 (none of the later columns: node, fallback_steps, bound_miss_rate) is
    # read and resumed in its own columns
    legacy = tmp_path / "legacy"
    shutil.copytree(tmp_path / "whole", legacy)
    table = list(csv.reader((legacy / "runs.csv").read_text(encoding="utf-8").splitlines()))
    node = table[0].index("node")
    assert table[0][node:node + 3] == ["node", "fallback_steps", "bound_miss_rate"]
    old = [row[:node] for row in table]
    with (legacy / "runs.csv").open("w", newline="", encoding="utf-8") as fh:
        csv.writer(fh).writerows(old[:-1])  # the last run is missing
    assert run_sweep(s, legacy, workers=1) == whole
    table = list(csv.reader((legacy / "runs.csv").read_text(encoding="utf-8").splitlines()))
    assert table[0] == old[0] and len(table) == len(old)
    assert all(len(row) == len(old[0]) for row in table)
    assert {r["node"] for r in read_rows(legacy / "runs.csv", s)} == {""}
    r = subprocess.run([sys.executable, "-m", "robot_safety", "sweep", "paper_case2", "--filters",
                        "cbf", "--runs", "3", "--seed", "1", "--set", "sim.duration=0.4",
                        "--vary", "contact.true.n=uniform(0.9, 1.5)", "--out", str(torn)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "line 3: run = 'cbf' is not an integer" in r.stderr.strip().splitlines()[-1]


def test_an_address_nothing_listens_on_fails_at_once_in_one_line(tmp_path):
    import socket
    import time

    with socket.socket() as sock:  # a port that was free a moment ago: nothing listens
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "robot_safety", "sweep", "paper_case2", "--filters",
                        "cbf", "--runs", "2", "--set", "sim.duration=0.3", "--address",
                        f"127.0.0.1:{port}", "--out", str(tmp_path / "s")],
                       capture_output=True, text=True, timeout=120)
    assert time.monotonic() - t0 < 30
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "nothing listens there" in lines[0], r.stderr
    assert not (tmp_path / "s").exists()  # refused before the folder was taken


@pytest.mark.slow
def test_a_local_sweep_starts_its_own_ray_beside_another_instance(tmp_path):
    """Another Ray instance runs on the machine (and RAY_ADDRESS names it): a sweep without
    --address starts and stops its own, runs none of its tasks there, leaves it running."""
    pytest.importorskip("ray")
    import os
    import shutil
    import socket
    import tempfile
    import time

    from _procs import end_session, session_processes

    ray_cli = shutil.which("ray") or str(Path(sys.executable).with_name("ray"))
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    ray_dir = tempfile.mkdtemp(prefix="rs-ray-", dir="/tmp")  # short: Unix socket names
    head = subprocess.Popen(
        [ray_cli, "start", "--head", "--block", f"--port={port}", "--num-cpus=1",
         "--include-dashboard=false", "--node-ip-address=127.0.0.1", f"--temp-dir={ray_dir}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    address = f"127.0.0.1:{port}"
    jobs_on_head = ("import logging, ray; from ray._private import state; "
                    f"ray.init(address='{address}', logging_level=logging.ERROR, "
                    "log_to_driver=False); print(len(state.jobs())); ray.shutdown()")
    try:
        deadline = time.monotonic() + 90
        while subprocess.run([ray_cli, "status", f"--address={address}"],
                             capture_output=True).returncode != 0:
            assert head.poll() is None, "ray start --head exited"
            assert time.monotonic() < deadline, "the head did not come up in 90 s"
            time.sleep(1.0)
        out = tmp_path / "study"
        r = subprocess.run([sys.executable, "-m", "robot_safety", "sweep", "paper_case2",
                            "--filters", "cbf", "--runs", "2", "--set", "sim.duration=0.3",
                            "--workers", "1", "--out", str(out)],
                           env={**os.environ, "RAY_ADDRESS": address}, capture_output=True,
                           text=True, timeout=300)
        assert r.returncode == 0, r.stderr  # joining the other would refuse --workers
        assert json.loads((out / "sweep.json").read_text())["filters"]["cbf"]["runs"] == 2
        # the other instance saw no driver of the sweep: only this check's own
        check = subprocess.run([sys.executable, "-c", jobs_on_head], capture_output=True,
                               text=True, timeout=120)
        assert check.stdout.strip().splitlines()[-1] == "1", check.stdout + check.stderr
        assert head.poll() is None
    finally:
        head.kill()
        head.wait()
        end_session(head.pid)  # the head's processes, and only them
        shutil.rmtree(ray_dir, ignore_errors=True)
    assert session_processes(head.pid) == []


def test_the_sweep_progress_line_says_the_time_left_for_the_whole_sweep():
    from robot_safety.sweep import sweep_progress

    # resumed with 2 rows on disk: 3 of this command's 12 done in a minute, 9 to go
    assert sweep_progress(3, 12, 2, 1, 60.0) == ("5/14 rows (3.0/min), sweep ~3 min 00 s "
                                                 "left, violating so far 1")
    assert sweep_progress(12, 12, 0, 0, 30.0).endswith("sweep <1 s left, violating so far 0")


@pytest.mark.browser
def test_the_sweep_table_fits_a_1400px_window(tmp_path):
    """Long verdict badges wrap inside the filter cell: the table never scrolls sideways."""
    from _browser import table_overflow

    from robot_safety.sweep.report import write_sweep_report

    names = ("none", "cbf", "acbf", "racbf", "gpcbf", "gpracbf")
    s = study(filters=names, runs=4, vary=(("contact.true.n", "uniform(0.9, 1.5)"),))
    rows = [{"run": i, "filter": f, "contact.true.n": 1.0 + 0.1 * i, "completed": "True",
             "diverged": "False", "violations_all_episodes": int(f == "none"),
             "max_violation_all_episodes_N": 4.321 if f == "none" else 0.0,
             "constrained_mean_margin_N": -3.456 if f == "none" else 0.1234,
             "status": "no-contact" if f == "acbf" else ("violated" if f == "none" else "safe"),
             "time_s": 0.1, "node": "a-rather-long-host-name.example"}
            for i in range(4) for f in names]
    page = write_sweep_report(json.loads(json.dumps(statistics(rows, s))), rows, tmp_path)
    assert "no verdict: no valid run; 4 of 4 runs never pressed" in page.read_text()
    overflow = table_overflow(page, tmp_path)
    assert overflow and all(v <= 0 for v in overflow), overflow
