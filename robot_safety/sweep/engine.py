"""Running a sweep on Ray: the tasks, the cluster address, signals and progress.

:func:`run_sweep` takes the study's folder, runs the missing rows as Ray tasks
(:func:`run_one`), appending each row as it finishes, and writes ``sweep.json`` and the report.
SIGTERM and Ctrl-C stop it cleanly; :func:`check_address` refuses an unreachable cluster at
once, and :func:`sweep_progress` writes its progress lines.
"""

from __future__ import annotations

import contextlib
import csv
import json
import logging
import math
import os
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from robot_safety.errors import ConfigError, InputError, ScenarioError
from robot_safety.fileio import locked_out_dir, shown, write_text_atomic
from robot_safety.sweep.rows import violated
from robot_safety.sweep.stats import statistics
from robot_safety.sweep.store import _file_columns, prepare_out, read_rows
from robot_safety.sweep.study import Study, run_config, sample_run, validate_study

log = logging.getLogger(__name__)


def node_name() -> str:
    """Which machine runs this: the host name (a Ray task's own node's, from inside it)."""
    return socket.gethostname() or "unknown"


def run_one(study: Study, index: int, filter_name: str) -> dict[str, Any]:
    """Run ``filter_name`` on run ``index``'s scenario: its ``runs.csv`` row (no files).

    A sampled scenario the config refuses (only possible past :data:`FULL_CHECK_RUNS`, for an
    unbounded DIST) gives a row with ``status = "invalid"``: an invalid run, never a safe one.
    """
    from robot_safety.metrics import force_noise_std, summarize
    from robot_safety.sim import run_filter

    t0 = time.perf_counter()
    values, noise_seed = sample_run(study, index)
    row: dict[str, Any] = {"run": index, "filter": filter_name, "seed": noise_seed, **values,
                           "node": node_name()}
    try:
        cfg = run_config(study, values)
        run = run_filter(cfg, filter_name, seed=noise_seed)
    except (ConfigError, ScenarioError) as exc:
        log.warning("run %d (%s): sampled scenario refused: %s", index, filter_name, exc)
        row.update(completed=False, diverged=False, episodes=0, violations=0,
                   violations_all_episodes=0, max_violation_all_episodes_N=0.0,
                   constrained_mean_margin_N=math.nan, infeasible_steps=0,
                   infeasible_steps_all_episodes=0, status="invalid",
                   time_s=round(time.perf_counter() - t0, 3), fallback_steps=0,
                   bound_miss_rate="")
        return row
    s = summarize(run, cfg.f_limit, force_noise_std(cfg))
    row.update(completed=s.completed, diverged=s.diverged, episodes=s.episodes,
               violations=s.violations, violations_all_episodes=s.violations_all_episodes,
               max_violation_all_episodes_N=s.max_violation_all_episodes_N,
               constrained_mean_margin_N=s.constrained_mean_margin_N,
               infeasible_steps=s.infeasible_steps,
               infeasible_steps_all_episodes=s.infeasible_steps_all_episodes, status=s.status,
               time_s=round(time.perf_counter() - t0, 3), fallback_steps=s.fallback_steps,
               bound_miss_rate=("" if s.bound_miss_rate_all_episodes is None
                                else round(s.bound_miss_rate_all_episodes, 6)))
    return row


ProgressFn = Callable[[str], None]


def run_sweep(study: Study, out: Path, *, workers: int | None = None, address: str | None = None,
              progress: ProgressFn | None = None,
              on_row: Callable[[dict[str, Any]], None] | None = None,
              validated: bool = False, command: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the missing rows of ``study`` on Ray, appending them to ``out/runs.csv``.

    Args:
        study: the sweep.
        out: its folder (new, empty, or the same study's: then only missing rows run). It is
            locked before anything in it is read or written.
        workers: CPUs of the local Ray (default: all); ignored with ``address``.
        address: an existing Ray cluster to join (``ray start --head`` prints it); without it
            the sweep starts a Ray instance of its own (never another's), stopped at the end.
        progress: callback receiving progress lines.
        on_row: callback receiving each finished row (after it is on disk).
        validated: the caller has run :func:`validate_study` on ``study`` already.
        command: the command line, for the folder's marker.

    Returns:
        The ``sweep.json`` dict (also written).

    Raises:
        InputError: the folder is unusable or busy, its ``runs.csv`` has a corrupt row, or
            ``address`` cannot be reached.
    """
    if not validated:
        validate_study(study, progress)
    if address:  # before the folder is taken: an unreachable cluster leaves nothing behind
        check_address(address)
    with locked_out_dir(out):  # one sweep at a time reads and appends a study's runs.csv
        prepare_out(out, study, command)
        csv_path = out / "runs.csv"
        rows = read_rows(csv_path, study, repair=True, notice=progress or log.warning)
        done = {(int(r["run"]), r["filter"]) for r in rows}
        todo = [(i, f) for i in range(study.runs) for f in study.filters if (i, f) not in done]
        columns = _file_columns(csv_path, study)
        if todo:
            _execute(study, todo, csv_path, columns, rows, workers, address, progress, on_row)
        rows = read_rows(csv_path, study)
        summary = statistics(rows, study)
        write_text_atomic(out / "sweep.json", json.dumps(summary, indent=1) + "\n")
        from robot_safety.sweep.report import write_sweep_report

        write_sweep_report(summary, rows, out)
    return summary


#: Seconds an ``--address`` may take to answer before the sweep gives up on it.
ADDRESS_TIMEOUT_S: float = 10.0

#: The client preface of HTTP/2 and an empty SETTINGS frame: a gRPC server (a Ray head's GCS)
#: answers with a SETTINGS frame of its own.
_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"


def check_address(address: str, timeout: float = ADDRESS_TIMEOUT_S) -> None:
    """Fail at once, in one line, when ``address`` is not a Ray head that answers.

    Ray's own connection retries an unreachable address for ever; this checks first that the
    host resolves, that something accepts a connection on the port within ``timeout`` and that
    it speaks gRPC (as a Ray head's GCS does). ``auto`` (the head started on this machine) is
    left to Ray.

    Raises:
        InputError: naming the address and what failed.
    """
    if address == "auto":
        return
    where = f"--address '{shown(address)}'"
    text = address.removeprefix("ray://")
    host, sep, port_text = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise InputError(f"{where}: expected HOST:PORT of a Ray head (ray start --head prints "
                         f"it), e.g. 127.0.0.1:6379")
    try:
        with socket.create_connection((host, int(port_text)), timeout=timeout) as sock:
            sock.settimeout(timeout)
            sock.sendall(_H2_PREFACE)
            answer = sock.recv(9)
    except socket.gaierror as exc:
        raise InputError(f"{where}: cannot resolve the host ({exc.strerror or exc})") from None
    except ConnectionRefusedError:
        raise InputError(f"{where}: nothing listens there (connection refused); start the "
                         f"cluster with 'ray start --head', or drop --address to run on "
                         f"this machine") from None
    except TimeoutError:
        raise InputError(f"{where}: no answer within {timeout:g} s") from None
    except OSError as exc:
        raise InputError(f"{where}: cannot connect ({exc.strerror or exc})") from None
    if len(answer) < 9 or answer[3] != 0x04:
        raise InputError(f"{where}: something answers there, but not a Ray head (no gRPC)")


def _descendants(pid: int) -> list[int]:
    """The live processes below ``pid`` (Linux ``/proc``; empty elsewhere)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if fields[0] != "Z":
            children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, stack = [], list(children.get(pid, []))
    while stack:
        child = stack.pop()
        found.append(child)
        stack.extend(children.get(child, []))
    return found


def _end_leftovers(pid: int, grace_s: float = 5.0) -> None:
    """After Ray's shutdown, end what is left of the processes it started below ``pid``."""
    deadline = time.monotonic() + grace_s
    while _descendants(pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    for sig in (signal.SIGTERM, signal.SIGKILL):
        left = _descendants(pid)
        if not left:
            return
        for child in left:
            try:
                os.kill(child, sig)
            except ProcessLookupError:
                pass
        time.sleep(0.5)


def _execute(study: Study, todo: list[tuple[int, str]], csv_path: Path, columns: list[str],
             rows: list[dict[str, Any]], workers: int | None, address: str | None,
             progress: ProgressFn | None,
             on_row: Callable[[dict[str, Any]], None] | None) -> None:
    """Run ``todo`` on Ray, appending each row to ``csv_path`` as it finishes.

    SIGTERM and Ctrl-C only set a flag here, read between waits (an exception raised inside
    Ray's own calls can abort its core); the sweep then stops as :class:`KeyboardInterrupt`,
    cancels what is pending, shuts its Ray down with the signals held off, and ends any of the
    processes it started that outlive that.
    """
    try:
        import ray
    except ImportError:
        raise InputError("robot-safety sweep needs Ray: pip install 'robot_safety[sweep]'") \
            from None
    main = threading.current_thread() is threading.main_thread()
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    handled = (signal.SIGTERM, signal.SIGINT)
    previous = {sig: signal.getsignal(sig) for sig in handled} if main else {}
    for sig in previous:
        signal.signal(sig, on_signal)
    started_here = not ray.is_initialized()
    try:
        if started_here:
            _init_ray(ray, address, workers, keep_handler=bool(previous))
            for sig in previous:  # in case Ray replaced it after all
                signal.signal(sig, on_signal)
        _run_tasks(ray, study, todo, csv_path, columns, rows, progress, on_row, stop)
    finally:
        for sig in previous:  # no signal interrupts the cleanup
            signal.signal(sig, signal.SIG_IGN)
        try:
            if started_here:
                with _signals_ignored(tuple(previous)), contextlib.suppress(Exception):
                    ray.shutdown()  # (also after a start cut short)
                if not address:
                    _end_leftovers(os.getpid())
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)


@contextlib.contextmanager
def _signals_ignored(signals: tuple[int, ...]) -> Iterator[None]:
    """Keep ``signals`` ignored at the C level while inside (for ``ray.shutdown``).

    Ray's shutdown resets SIGTERM to its default action about 0.3 s in and takes a second more:
    a second SIGTERM then would kill the process before it ends its Ray's processes. A thread
    sets the action back to "ignore" every few milliseconds meanwhile (through libc: only the
    main thread may call :func:`signal.signal`); the caller restores its handlers afterwards.
    """
    import ctypes

    try:
        libc = ctypes.CDLL(None)
        libc.signal.argtypes, libc.signal.restype = [ctypes.c_int, ctypes.c_void_p], \
            ctypes.c_void_p
    except (OSError, AttributeError):
        yield
        return
    done = threading.Event()

    def hold() -> None:
        while True:
            for sig in signals:
                libc.signal(int(sig), 1)  # SIG_IGN
            if done.wait(0.005):
                return

    keeper = threading.Thread(target=hold, name="sweep-signals", daemon=True)
    keeper.start()
    try:
        yield
    finally:
        done.set()
        keeper.join()


def _init_ray(ray: Any, address: str | None, workers: int | None, keep_handler: bool) -> None:
    """Start the sweep's own Ray instance, or join ``address``.

    ``ray.init`` replaces the SIGTERM handler with one that exits the process at once (and
    another whose exit can abort Ray's core): with ``keep_handler`` the sweep's own stays,
    through the hook Ray installs them with, so a SIGTERM during the start is read like any
    other.

    Raises:
        InputError: Ray refused to start or join.
    """
    utils = getattr(getattr(ray, "_private", None), "utils", None)
    install = getattr(utils, "set_sigterm_handler", None) if keep_handler else None
    if install is not None:
        utils.set_sigterm_handler = lambda handler: None  # type: ignore[union-attr]
    try:
        if address:
            ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
        else:  # always an instance of its own, never a cluster already running
            ray.init(address="local", num_cpus=workers, include_dashboard=False,
                     log_to_driver=False, logging_level=logging.WARNING)
    except (ConnectionError, ValueError, RuntimeError) as exc:
        raise InputError(f"{'--address ' + shown(address) if address else 'Ray'}: cannot start "
                         f"or join Ray: {' '.join(str(exc).split())}") from None
    finally:
        if install is not None:
            utils.set_sigterm_handler = install  # type: ignore[union-attr]


def sweep_progress(done: int, todo: int, before: int, violating: int, elapsed: float) -> str:
    """A sweep's progress line, with the time left for the whole sweep.

    Args:
        done: rows finished by this command.
        todo: rows this command runs.
        before: rows already in ``runs.csv`` when it started (a resumed sweep).
        violating: violating rows so far, the earlier ones included.
        elapsed: seconds since this command's first task was submitted.

    Returns:
        ``"12/300 rows (5.1/min), sweep ~56 min 10 s left, violating so far 2"``: the time
        left is the rows left at the rate this command has finished them (every worker's).
    """
    from robot_safety.runner import format_duration

    rate = done / max(elapsed, 1e-9)
    left = format_duration((todo - done) / rate) if rate > 0 else "?"
    return (f"{done + before}/{todo + before} rows ({rate * 60:.1f}/min), sweep "
            f"{'' if left.startswith('<') else '~'}{left} left, violating so far {violating}")


def _run_tasks(ray: Any, study: Study, todo: list[tuple[int, str]], csv_path: Path,
               columns: list[str], rows: list[dict[str, Any]], progress: ProgressFn | None,
               on_row: Callable[[dict[str, Any]], None] | None, stop: threading.Event) -> None:
    """Submit ``todo`` a window at a time and write the rows as they come."""
    task = ray.remote(num_cpus=1, max_retries=2)(run_one)
    cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
    window = max(64, 4 * cpus)  # tasks in flight: enough to keep every CPU busy
    queue = iter(todo)
    pending: dict[Any, tuple[int, str]] = {}

    def submit() -> None:
        for i, f in queue:
            pending[task.remote(study, i, f)] = (i, f)
            if len(pending) >= window:
                return

    new_file = not csv_path.is_file() or csv_path.stat().st_size == 0
    t0, n_done, bad = time.perf_counter(), 0, sum(violated(r) for r in rows)
    try:
        submit()
        with csv_path.open("a", newline="", encoding="utf-8") as fh:
            writer = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
            if new_file:
                writer.writeheader()
                fh.flush()
            while pending:
                if stop.is_set():
                    raise KeyboardInterrupt
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
                for ref in ready:
                    pending.pop(ref)
                    row = ray.get(ref)
                    writer.writerow(row)
                    fh.flush()
                    n_done += 1
                    bad += violated(row)
                    if progress is not None:
                        progress(sweep_progress(n_done, len(todo), len(rows), bad,
                                                time.perf_counter() - t0))
                    if on_row is not None:
                        on_row(row)
                submit()
        if stop.is_set():
            raise KeyboardInterrupt
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
