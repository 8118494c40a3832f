"""Run a scenario for one or several filters and write every output (the CLI's code path)."""

from __future__ import annotations

import importlib.metadata
import logging
import math
import platform
import re
import signal
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robot_safety import __version__
from robot_safety.config import ScenarioConfig
from robot_safety.errors import ScenarioError
from robot_safety.fileio import claim_out_dir, locked_out_dir
from robot_safety.filters import FILTERS, make_filter
from robot_safety.metrics import FilterSummary, best_filter, force_noise_std, summarize
from robot_safety.output import trajectory_file, write_json, write_trajectory
from robot_safety.plants import make_plant, plant_class
from robot_safety.plots import plot_force, plot_gp, plot_margin
from robot_safety.report import write_report
from robot_safety.sim import RunResult, run_filter
from robot_safety.trajectory import Trajectory, TrajectoryFile

log = logging.getLogger(__name__)

ProgressFn = Callable[[str], None]


def validate_scenario(cfg: ScenarioConfig, filters: list[str]) -> None:
    """Build the plant and every filter once, so bad input fails before anything runs.

    Raises:
        ConfigError, ScenarioError: the scenario cannot run.
    """
    plant = make_plant(cfg)
    start = plant.true_state()
    if start.f < cfg.f_limit:
        raise ScenarioError(f"the start state is already past the limit: f_c = {start.f:.3g} N < "
                            f"f_limit = {cfg.f_limit:g} N at penetration {start.x:.3g} m (check "
                            f"the initial state, e.g. point_mass.x0, or arm.plane)")
    for name in filters:
        make_filter(name, cfg, plant.mass, plant.axis_noise_std, plant.force_noise_std)


#: Longest scenario part of a default output folder's name (the rest is the time).
MAX_FOLDER_NAME: int = 64


def default_out_dir(cfg: ScenarioConfig) -> Path:
    """``runs/<scenario>-<timestamp>/``, the name reduced to a short safe folder name in runs/."""
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", cfg.scenario).strip("._")[:MAX_FOLDER_NAME]
    return Path("runs") / f"{name.rstrip('._') or 'scenario'}-{time.strftime('%Y%m%d-%H%M%S')}"


def check_out_dir(out_dir: Path, force: bool = False, *, kind: str = "run",
                  command: list[str] | None = None, protected: tuple[Path, ...] = ()) -> None:
    """Take the locked ``out_dir`` for a run (:func:`robot_safety.fileio.claim_out_dir`).

    A new or empty folder is taken; a used one is refused unless ``force``, which removes only
    robot-safety's outputs (the filter folders' included) from a folder that carries its marker.

    Raises:
        InputError: ``out_dir`` is not empty (without ``force``), not robot-safety's, a place
            ``force`` never clears, or not writable.
    """
    claim_out_dir(out_dir, force=force, kind=kind, command=command, protected=protected,
                  subfolders=tuple(FILTERS))


def library_versions(dists: tuple[str, ...]) -> dict[str, str | None]:
    """The installed version of each distribution (``None`` if it is not installed)."""
    versions: dict[str, str | None] = {}
    for dist in dists:
        try:
            versions[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            versions[dist] = None
    return versions


def run_record(cfg: ScenarioConfig, overrides: list[str] | None = None,
               command: list[str] | None = None) -> dict[str, Any]:
    """How a run was configured and on what: for ``summary.json`` and the report header.

    The resolved config (every key), the ``--set`` overrides, the command line, the start time,
    the versions of the package and its main dependencies, the git commit when the package runs
    from a checkout, and the platform.
    """
    versions = {"robot_safety": __version__,
                **library_versions(("numpy", "scipy", "pin", "proxsuite", "clarabel", "cvxpy",
                                    "meshcat"))}
    return {"config": cfg.to_dict(), "overrides": list(overrides or []),
            "command": list(command) if command is not None else None,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "versions": versions,
            "git_commit": _git_commit(), "platform": platform.platform(),
            "python": platform.python_version()}


def _git_commit() -> str | None:
    """The commit of the checkout this package runs from (``+dirty`` if modified), or None."""
    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+dirty" if dirty else "")


@dataclass(frozen=True)
class ScenarioResult:
    """A scenario's run, typed: what :func:`run_scenario` and :func:`robot_safety.simulate` return.

    Attributes:
        config: the scenario as run.
        seed: its noise seed.
        filters: name -> typed summary, in run order.
        runs: name -> the run (every episode's trajectory, the filter's statistics).
        out_dir: where the outputs were written, or ``None``.
        summary: the ``summary.json`` written there (empty when nothing was written).
    """

    config: ScenarioConfig
    seed: int
    filters: dict[str, FilterSummary]
    runs: dict[str, RunResult]
    out_dir: Path | None = None
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def best(self) -> str | None:
        """The least conservative filter that was safe in every episode (or ``None``)."""
        return best_filter(self.filters)

    def trajectory(self, name: str) -> Trajectory:
        """Filter ``name``'s reported episode."""
        return self.runs[name].final.trajectory

    def trajectory_file(self, name: str) -> TrajectoryFile:
        """Filter ``name``'s ``trajectory.npz`` (its arrays: :meth:`TrajectoryFile.arrays`)."""
        return trajectory_file(self.runs[name], self.config)


def run_scenario(cfg: ScenarioConfig, filters: list[str], out_dir: Path, *,
                 seed: int | None = None, progress: ProgressFn | None = None,
                 write_replays: bool = True, overrides: list[str] | None = None,
                 command: list[str] | None = None, force: bool = False,
                 jobs: int = 1, config_path: Path | None = None) -> ScenarioResult:
    """Run ``filters`` on ``cfg``, writing outputs into ``out_dir`` as each filter finishes.

    ``summary.json`` is rewritten after every filter, so an interrupted compare keeps what it
    finished; it carries the run record (:func:`run_record`, with ``overrides`` and
    ``command``) and, at the end, the duration. An interrupt (Ctrl-C, or SIGTERM where the
    caller maps it to :class:`KeyboardInterrupt`) writes ``"interrupted": true`` and the report
    of the finished filters before it propagates. ``out_dir`` is locked before anything in it is
    read, cleared or written, and stays locked while the run writes it; it must be new or empty
    (``force`` replaces robot-safety's outputs of an earlier run, never anything else, nor
    around ``config_path``, the config file being run). Returns the typed results, the
    ``summary.json`` written among them (:attr:`ScenarioResult.summary`). With ``jobs > 1`` the
    filters run in that many worker processes (learning filters started first); each filter's
    run depends on the config and the seed alone, so the outputs equal the serial run's.

    Raises:
        InputError: ``out_dir`` is unusable or busy.
    """
    seed = cfg.seed if seed is None else seed
    validate_scenario(cfg, filters)
    if progress is not None:  # every line then says the time left for the whole command
        progress = RunEta(cfg, filters, min(jobs, len(filters)), progress)
    with locked_out_dir(out_dir):
        check_out_dir(out_dir, force, kind="run" if len(filters) == 1 else "compare",
                      command=command, protected=() if config_path is None else (config_path,))
        with _Workers(min(jobs, len(filters)), progress) as workers:
            results: dict[str, tuple[FilterSummary, RunResult]] = {}
            summary = _run_into(cfg, filters, out_dir, seed, progress, write_replays,
                                run_record(cfg, overrides, command), results, workers)
    return ScenarioResult(cfg, seed, {n: results[n][0] for n in filters},
                          {n: results[n][1] for n in filters}, out_dir, summary)


def _filter_outputs(cfg: ScenarioConfig, name: str, seed: int, out_dir: Path, one_replay: bool,
                    progress: ProgressFn | None,
                    ) -> tuple[FilterSummary, RunResult, dict[str, Any], TrajectoryFile]:
    """Run one filter and write its own outputs (``<filter>/``): one job of a compare.

    Returns its typed summary, the run, its ``summary.json`` entry and its trajectory file.
    A top-level function, so a worker process can run it.
    """
    run: RunResult = run_filter(cfg, name, seed=seed, progress=progress)
    result = summarize(run, cfg.f_limit, force_noise_std(cfg))
    entry = result.to_dict()
    record = trajectory_file(run, cfg)
    fdir = out_dir / name
    write_trajectory(fdir / "trajectory.npz", record)
    arrays = record.arrays()
    one = {name: arrays}
    plot_force(one, cfg.f_limit, fdir / "force.png", f"{cfg.scenario}: {name}")
    plot_margin(one, fdir / "margin.png", f"{cfg.scenario}: {name}")
    if result.gp is not None:
        plot_gp(one, {name: result.gp.beta}, fdir / "gp_posterior.png",
                f"{cfg.scenario}: {name}")
    if one_replay and plant_class(cfg.plant).arm_joints and cfg.replay.enabled:
        from robot_safety.replay import write_replay

        write_replay({name: arrays}, fdir / "replay.html", fps=cfg.replay.fps,
                     title=f"{cfg.scenario}: {name}")
        entry["replay"] = f"{name}/replay.html"
    return result, run, entry, record


_WORKER_QUEUE: Any = None  # in a compare's worker process: where its progress lines go


def _init_worker(queue: Any) -> None:
    """A worker's start: where its progress goes, and the default signal handling.

    A forked worker inherits the command's handlers (SIGTERM raising KeyboardInterrupt, which
    the pool would catch as a task's error and go on); it gets the defaults back: SIGTERM ends
    it, and Ctrl-C, sent to the whole process group, is left to the parent, which ends the
    workers.
    """
    global _WORKER_QUEUE
    _WORKER_QUEUE = queue
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _queue_progress(line: str) -> None:
    """A worker's progress callback: the line goes to the parent, which prints it."""
    if _WORKER_QUEUE is not None:
        _WORKER_QUEUE.put(line)


def _learns(cfg: ScenarioConfig, name: str) -> bool:
    """Whether filter ``name`` learns over several episodes (its entry's capability)."""
    return name in FILTERS.names("learns")


def _cost_order(filters: list[str]) -> list[str]:
    """``filters`` with the learning ones (several episodes each) first: they start first."""
    learning = set(FILTERS.names("learns"))  # the entries' capability: nothing is built
    return sorted(filters, key=lambda n: (n not in learning, filters.index(n)))


def format_duration(seconds: float) -> str:
    """A time left, to the precision a reader needs: ``"<1 s"``, ``"42 s"``, ``"3 min 05 s"``."""
    if not math.isfinite(seconds):
        return "?"
    s = round(max(seconds, 0.0))
    if s < 1:
        return "<1 s"
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


#: A step line of :func:`robot_safety.loop.step_progress` (what :class:`RunEta` reads).
STEP_LINE = re.compile(r"^(?P<name>[^:]+): episode (?P<episode>\d+), step (?P<step>\d+)/"
                       r"(?P<steps>\d+), (?P<rate>[\d,.]+|inf) steps/s")


class RunEta:
    """Progress lines with the time left for the whole run or compare appended.

    Reads each filter's step lines (:data:`STEP_LINE`): its episode, its step and its step
    rate. A filter that learns runs from ``learning.min_episodes`` to ``learning.max_episodes``
    episodes (it stops when its learning converges), so the time left is a range, from the
    fewest episodes to the most; a filter that does not learn runs one. A filter not started
    yet is estimated at the mean rate of those running; with ``jobs`` processes the filters
    share them (the time left is at least the longest running filter's).

    Args:
        cfg: the scenario (horizon, learning caps).
        filters: the filters of the run.
        jobs: processes running the filters.
        progress: where the lines go.
    """

    def __init__(self, cfg: ScenarioConfig, filters: list[str], jobs: int,
                 progress: ProgressFn) -> None:
        self.progress, self.jobs = progress, max(1, jobs)
        self.kind = "compare" if len(filters) > 1 else "run"
        lc = cfg.learning
        self.caps = {n: ((lc.min_episodes, lc.max_episodes) if _learns(cfg, n) else (1, 1))
                     for n in filters}
        self.n_steps = int(cfg.sim.n_steps)
        self.at: dict[str, tuple[int, int]] = {}  # name -> (episode, step) of its last line
        self.rate: dict[str, float] = {}  # name -> steps/s
        self.last_line: dict[str, float] = {}  # name -> when its last step line came [s]
        self.after: list[float] = []  # from a filter's last step to its outputs written [s]
        self.done: set[str] = set()

    def finish(self, name: str) -> None:
        """Filter ``name`` has finished (its outputs are written)."""
        self.done.add(name)
        if name in self.last_line:  # what its plots and files took: the others take as long
            self.after.append(time.monotonic() - self.last_line[name])

    def left(self) -> tuple[float, float] | None:
        """The fewest and the most seconds left, or None before any rate is known."""
        if not self.rate:
            return None
        mean_rate = sum(self.rate.values()) / len(self.rate)
        after = sum(self.after) / len(self.after) if self.after else 0.0
        bounds = []
        for cap in (0, 1):  # the fewest episodes, then the most
            times = {}
            for name, caps in self.caps.items():
                if name in self.done:
                    continue
                episode, step = self.at.get(name, (1, 0))
                total = max(caps[cap], episode) * self.n_steps
                times[name] = after + (total - ((episode - 1) * self.n_steps + step)) / \
                    self.rate.get(name, mean_rate)
            running = [t for n, t in times.items() if n in self.at]
            bounds.append(max(max(running, default=0.0), sum(times.values()) / self.jobs))
        return bounds[0], bounds[1]

    def suffix(self) -> str:
        """``"; compare 2/6 done, ~40 s to 1 min 15 s left"`` (empty before a rate is known)."""
        left = self.left()
        if left is None:
            return ""
        lo, hi = (format_duration(t) for t in left)
        when = hi if lo == hi else f"{lo} to {hi}"
        done = f" {len(self.done)}/{len(self.caps)} done," if self.kind == "compare" else ""
        return f"; {self.kind}{done} {'' if when.startswith('<') else '~'}{when} left"

    def __call__(self, line: str) -> None:
        """Pass ``line`` on, with the time left when it is a step line or a filter's end."""
        found = STEP_LINE.match(line)
        if found is not None and found["name"] in self.caps:
            name = found["name"]
            self.at[name] = (int(found["episode"]), int(found["step"]))
            self.last_line[name] = time.monotonic()
            rate = float(found["rate"].replace(",", ""))
            if math.isfinite(rate) and rate > 0:
                self.rate[name] = rate
            self.progress(line + self.suffix())
        elif line.split(":", 1)[0] in self.done:  # a filter's result line
            self.progress(line + self.suffix())
        else:
            self.progress(line)


def _run_into(cfg: ScenarioConfig, filters: list[str], out_dir: Path, seed: int,
              progress: ProgressFn | None, write_replays: bool, record: dict[str, Any],
              results: dict[str, tuple[FilterSummary, RunResult]],
              workers: _Workers) -> dict[str, Any]:
    t_start = time.perf_counter()
    summary: dict[str, Any] = {
        "scenario": cfg.scenario, "plant": cfg.plant, "f_limit_N": cfg.f_limit, "seed": seed,
        "barrier": cfg.filter.barrier, "gp_data": cfg.gp.data, "version": __version__,
        "record": record, "filters": {},
    }
    if plant_class(cfg.plant).arm_joints:
        summary["robot"] = cfg.arm.urdf or cfg.arm.robot
    record["jobs"] = workers.jobs if workers.active else 1
    done: dict[str, tuple[dict[str, Any], TrajectoryFile]] = {}
    one_replay = write_replays and (len(filters) == 1 or cfg.replay.per_filter)

    def finished(name: str, out: tuple[FilterSummary, RunResult, dict[str, Any],
                                       TrajectoryFile]) -> None:
        result, run, entry, record = out
        results[name] = (result, run)
        done[name] = (entry, record)
        # in the requested order, whatever order the jobs finish in
        summary["filters"] = {n: done[n][0] for n in filters if n in done}
        write_json(out_dir / "summary.json", summary)
        if isinstance(progress, RunEta):
            progress.finish(name)
        if progress:
            progress(f"{name}: violations {entry['violations']}, min margin "
                     f"{entry['min_margin_N']:.3f} N, episodes {entry['episodes']}")

    try:
        if not workers.active:
            for j, name in enumerate(filters):
                if progress:
                    progress(f"{name} (filter {j + 1}/{len(filters)}): running "
                             f"{cfg.sim.duration:g} s at {1.0 / cfg.sim.dt:g} Hz")
                finished(name, _filter_outputs(cfg, name, seed, out_dir, one_replay, progress))
        else:
            workers.run(cfg, filters, seed, out_dir, one_replay, finished)
        trajs = {n: done[n][1].arrays() for n in filters}
        gps = {n: results[n][0].gp for n in filters}
        betas = {n: gp.beta for n, gp in gps.items() if gp is not None}
        if len(trajs) > 1:
            compare_replay = (write_replays and plant_class(cfg.plant).arm_joints
                              and cfg.replay.enabled)
            if compare_replay:  # in a worker when there are some: it builds while plots draw
                from robot_safety.replay import write_replay

                page = workers.call(write_replay, trajs, out_dir / "replay.html",
                                    fps=cfg.replay.fps, title=cfg.scenario)
            plot_force(trajs, cfg.f_limit, out_dir / "compare_force.png", cfg.scenario)
            plot_margin(trajs, out_dir / "compare_margin.png", cfg.scenario)
            plot_gp(trajs, betas, out_dir / "compare_gp_posterior.png", cfg.scenario)
            if compare_replay:
                page()
                summary["compare_replay"] = "replay.html"
    except KeyboardInterrupt:
        summary["interrupted"] = True
        _finish(summary, out_dir, t_start)
        raise
    _finish(summary, out_dir, t_start)
    return summary


def _warm() -> None:
    """A worker's first job: be started before the filters are handed out.

    A spawned worker imports this module with it (hence the plant, filters and plots).
    """


class _Workers:
    """The worker processes of a parallel compare.

    Forked where the platform can (Linux: a worker starts with this process's modules loaded,
    ~1 s sooner than a spawned one, which imports them again), spawned elsewhere. A run
    depends on its config and seed alone, so either gives the serial run's results.

    Started on entering; stopped on leaving, and on an
    error or an interrupt what has not started is cancelled and the workers are ended and
    reaped before this process goes on (none is left behind). With
    fewer than two jobs nothing is started (``active`` is false). The workers' progress lines
    are passed to ``progress`` in this process.
    """

    def __init__(self, jobs: int, progress: ProgressFn | None) -> None:
        self.jobs, self.progress = jobs, progress
        self.active = jobs > 1
        self._pool: Any = None
        self._lines: Any = None

    def __enter__(self) -> _Workers:
        if self.active:
            import concurrent.futures as cf
            import multiprocessing

            ctx = multiprocessing.get_context(
                "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
            self._lines = ctx.Queue() if self.progress else None
            self._pool = cf.ProcessPoolExecutor(max_workers=self.jobs, mp_context=ctx,
                                                initializer=_init_worker,
                                                initargs=(self._lines,))
            for _ in range(self.jobs):
                self._pool.submit(_warm)
        return self

    def __exit__(self, kind: Any, exc: Any, tb: Any) -> None:
        if self._pool is None:
            return
        if kind is None:
            self._pool.shutdown(wait=True)
        else:  # the processes first: shutdown() forgets them
            procs = list((getattr(self._pool, "_processes", None) or {}).values())
            self._pool.shutdown(wait=False, cancel_futures=True)
            for proc in procs:
                proc.terminate()
            for proc in procs:
                proc.join(timeout=10)
        self._drain()

    def call(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Callable[[], Any]:
        """Start ``fn(*args, **kwargs)`` in a worker (here, without workers); returns a wait.

        Calling the returned function gives the result (raising what ``fn`` raised).
        """
        if not self.active:
            result = fn(*args, **kwargs)
            return lambda: result
        return self._pool.submit(fn, *args, **kwargs).result

    def _drain(self) -> None:
        import queue as queue_mod

        while self._lines is not None and self.progress is not None:
            try:
                self.progress(self._lines.get_nowait())
            except (queue_mod.Empty, OSError, ValueError):
                return

    def run(self, cfg: ScenarioConfig, filters: list[str], seed: int, out_dir: Path,
            one_replay: bool, finished: Callable[[str, Any], None]) -> None:
        """Every filter's :func:`_filter_outputs` in the workers, learning filters first.

        Each filter's run depends on the config and the seed alone, so the results are those
        of the serial run; ``finished`` receives them as they come.
        """
        import concurrent.futures as cf

        order = _cost_order(filters)
        if self.progress:
            self.progress(f"{len(filters)} filters in {self.jobs} processes, started in the "
                          f"order {', '.join(order)}")
        futures = {self._pool.submit(_filter_outputs, cfg, name, seed, out_dir, one_replay,
                                     _queue_progress if self.progress else None): name
                   for name in order}
        pending = set(futures)
        while pending:
            ready, pending = cf.wait(pending, timeout=0.25, return_when=cf.FIRST_COMPLETED)
            self._drain()
            for fut in sorted(ready, key=lambda f: order.index(futures[f])):
                finished(futures[fut], fut.result())
        self._drain()


def _finish(summary: dict[str, Any], out_dir: Path, t_start: float) -> None:
    """Write the report and the final summary (with the run's duration)."""
    summary["best_filter"] = best_filter(summary["filters"])
    summary["report"] = "report.html"
    summary["record"]["duration_s"] = round(time.perf_counter() - t_start, 3)
    write_report(summary, out_dir)
    write_json(out_dir / "summary.json", summary)
