"""A compare in worker processes gives the serial run's results, bit for bit."""

from __future__ import annotations

import json

import numpy as np

from robot_safety.api import simulate

TIMING = ("filter_time_us", "step_time_us")


def _metrics(path):
    summary = json.loads((path / "summary.json").read_text())
    return {name: {k: v for k, v in entry.items() if k not in TIMING}
            for name, entry in summary["filters"].items()}, summary


def test_jobs_give_the_serial_results(tmp_path):
    over = ["sim.duration=1.2", "replay.enabled=false", "learning.max_episodes=3"]
    lines: list[str] = []
    serial = simulate("panda_case2", ["none", "cbf", "gpracbf"], overrides=over,
                      out_dir=tmp_path / "serial", jobs=1)
    par = simulate("panda_case2", ["none", "cbf", "gpracbf"], overrides=over,
                   out_dir=tmp_path / "par", jobs=2, progress=lines.append)
    a, sa = _metrics(tmp_path / "serial")
    b, sb = _metrics(tmp_path / "par")
    assert list(b) == ["none", "cbf", "gpracbf"]  # the requested order, not the finish order
    assert a == b
    assert sa["record"]["jobs"] == 1 and sb["record"]["jobs"] == 2
    assert sa["best_filter"] == sb["best_filter"]
    for name in a:
        with np.load(tmp_path / "serial" / name / "trajectory.npz") as x, \
                np.load(tmp_path / "par" / name / "trajectory.npz") as y:
            assert sorted(x.files) == sorted(y.files)
            for key in (k for k in x.files if k not in TIMING):
                np.testing.assert_array_equal(x[key], y[key], err_msg=f"{name}: {key}")
        assert serial.filters[name].violations == par.filters[name].violations
        np.testing.assert_array_equal(serial.trajectory(name).f_true,
                                      par.trajectory(name).f_true)
    # the workers' progress reached the caller's callback (a bound method: not picklable)
    assert any(line.startswith("gpracbf: episode 1") for line in lines)
    assert any("in 2 processes" in line for line in lines)


def _worker_signals(queue) -> None:
    import signal

    from robot_safety.runner import _init_worker

    _init_worker(None)
    queue.put((signal.getsignal(signal.SIGTERM) == signal.SIG_DFL,
               signal.getsignal(signal.SIGINT) == signal.SIG_IGN))


def test_a_forked_worker_gets_the_default_signals_back():
    """A compare's worker is forked from a command whose SIGTERM handler raises
    KeyboardInterrupt (which a pool worker would catch as a task's error and survive): its
    initializer puts SIGTERM back to the default (it ends the worker) and leaves Ctrl-C to the
    parent."""
    import multiprocessing
    import signal

    def raising(signum, frame):
        raise KeyboardInterrupt

    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    previous = signal.signal(signal.SIGTERM, raising)
    try:
        proc = ctx.Process(target=_worker_signals, args=(queue,))
        proc.start()
        assert queue.get(timeout=30) == (True, True)
        proc.join(timeout=30)
        assert proc.exitcode == 0
    finally:
        signal.signal(signal.SIGTERM, previous)
