"""Command line: ``robot-safety run | compare | replay | export | list | bench`` (see README.md).

Exit codes: 0 success, 2 bad input (config, CLI argument, file), 1 internal error.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import signal
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path

from robot_safety import __version__
from robot_safety.config import bundled_configs, check_filter_name, load_config
from robot_safety.errors import ConfigError, InputError, RobotSafetyError

DEFAULT_CONFIG = "panda_case2"
DEFAULT_FILTER = "gpracbf"


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"robot-safety: error: {message} (see 'robot-safety --help')\n")


def _seed_arg(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def _bounded(kind: type, lo: float, hi: float) -> Callable[[str], float | int]:
    """An argparse type: a number of ``kind`` within ``[lo, hi]``."""
    def parse(text: str) -> float | int:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"invalid {kind.__name__} value: {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be within [{lo:g}, {hi:g}], got {text}")
        return value  # type: ignore[no-any-return]
    return parse


def _filters_arg(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError("empty filter list")
    for i, n in enumerate(names):
        _filter_arg(n)
        if n in names[:i]:
            raise argparse.ArgumentTypeError(f"'{n}' is given twice")
    return names


def _filter_arg(name: str) -> str:
    try:
        check_filter_name(name, "filter")
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("filter: ")) from None
    return name


#: ``--log-level`` choices, by name.
LOG_LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING,
              "error": logging.ERROR}

#: The level of the progress lines: between INFO and WARNING, shown by default, hidden by
#: ``-q`` and ``--log-level warning`` or ``error``.
PROGRESS = 25
logging.addLevelName(PROGRESS, "PROGRESS")


def _logging_args(p: argparse.ArgumentParser, default: object) -> None:
    """Add ``-v``, ``-q`` and ``--log-level`` to ``p``.

    ``default`` is SUPPRESS on a subcommand, so that a flag given before the subcommand stays.
    """
    p.add_argument("-v", "--verbose", action="store_true", default=default,
                   help="log details (as --log-level info)")
    p.add_argument("-q", "--quiet", action="store_true", default=default,
                   help="only the result and errors: no progress lines, no warnings (as "
                   "--log-level error)")
    p.add_argument("--log-level", choices=tuple(LOG_LEVELS), default=default,
                   help="what is logged to stderr: debug, info (and progress), warning, error "
                   "(default: progress lines and warnings)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser."""
    p = _Parser(prog="robot-safety", description="Force-control safety filters for robots in "
                "contact (CBF, aCBF, RaCBF, GPCBF, GPRaCBF).")
    _logging_args(p, None)
    p.add_argument("--version", action="version", version=f"robot-safety {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    common = _Parser(add_help=False)
    _logging_args(common, argparse.SUPPRESS)

    def scenario_args(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("config", nargs="?", default=DEFAULT_CONFIG,
                        help=f"bundled config name or TOML path (default {DEFAULT_CONFIG})")
        sp.add_argument("--out", type=Path, help="output folder (default runs/<scenario>-<time>)")
        sp.add_argument("--seed", type=_seed_arg, help="noise seed >= 0 (default: the config's)")
        sp.add_argument("--force", action="store_true",
                        help="replace robot-safety's outputs in a used --out folder (one it "
                        "made: nothing else in it is touched)")
        sp.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="override a config key, e.g. contact.true.n=1.5")

    run = sub.add_parser("run", help="run one filter on a scenario", parents=[common])
    scenario_args(run)
    run.add_argument("--filter", type=_filter_arg, default=DEFAULT_FILTER,
                     help=f"a filter of robot-safety list (default {DEFAULT_FILTER})")
    cmp_ = sub.add_parser("compare", help="run several filters on a scenario side by side",
                          parents=[common])
    scenario_args(cmp_)
    cmp_.add_argument("--filters", type=_filters_arg, help="comma-separated (default: the "
                      "config's list, the paper's six)")
    cmp_.add_argument("--jobs", type=_bounded(int, 1, 256), help="filters run in this many "
                      "processes at once, same results as one (default: one per core)")
    rep = sub.add_parser("replay", help="turn an arm trajectory.npz into a self-contained "
                         "HTML page", parents=[common])
    rep.add_argument("trajectory", type=Path)
    rep.add_argument("--out", type=Path, help="output HTML (default: replay.html beside it)")
    rep.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    rep.add_argument("--fps", type=_bounded(float, 1.0, 1000.0), default=50.0,
                     help="playback frame rate, 1-1000")
    exp = sub.add_parser("export", help="a run folder's trajectories as ROS 2 messages in one "
                         "MCAP file (Foxglove, PlotJuggler)", parents=[common])
    exp.add_argument("run_dir", type=Path, help="a run or compare --out folder")
    exp.add_argument("--mcap", type=Path, required=True, metavar="FILE", help="the MCAP file")
    exp.add_argument("--force", action="store_true", help="replace an existing FILE")
    exp.add_argument("--time-origin", choices=("started", "zero"), default="started",
                     help="stamps from the run's recorded start (default) or from t = 0 at "
                     "the Unix epoch")
    swp = sub.add_parser("sweep", help="many randomized runs on Ray: how often is each filter "
                         "safe", parents=[common])
    swp.add_argument("config", nargs="?", default=DEFAULT_CONFIG,
                     help=f"bundled config name or TOML path (default {DEFAULT_CONFIG})")
    swp.add_argument("--filters", type=_filters_arg, help="comma-separated (default: the "
                     "config's list)")
    swp.add_argument("--runs", type=_bounded(int, 1, 1_000_000),
                     help="randomized runs per filter (default: the config's sweep.runs)")
    swp.add_argument("--seed", type=_seed_arg, help="study seed >= 0 (default: the config's "
                     "sweep.seed, 0)")
    swp.add_argument("--out", type=Path, help="study folder (default runs/sweep-<scenario>-"
                     "<time>); the same study's folder resumes it")
    swp.add_argument("--set", dest="overrides", action="append", default=[],
                     metavar="KEY=VALUE", help="override a config key for every run")
    swp.add_argument("--vary", action="append", default=[], metavar="KEY=DIST",
                     help="randomize a numeric key per run: uniform(a,b), loguniform(a,b), "
                     "normal(mu,sigma), choice(v1,v2,...)")
    swp.add_argument("--workers", type=_bounded(int, 1, 4096),
                     help="CPUs of the local Ray (default: all)")
    swp.add_argument("--address", help="join an existing Ray cluster (ray start --head)")
    lst = sub.add_parser("list", help="bundled configs and filters", parents=[common])
    lst.add_argument("--keys", action="store_true", help="every config key with its default")
    lst.add_argument("--robots", action="store_true", help="each bundled robot's contact frame "
                     "and start posture q0")
    bench = sub.add_parser("bench", help="filter and closed-loop timing benchmark",
                           parents=[common])
    bench.add_argument("--points", type=_bounded(int, 0, 5000), default=300,
                       help="GP data points, 0-5000")
    bench.add_argument("--steps", type=_bounded(int, 1, 1_000_000), default=2000,
                       help="timed steps per case, >= 1")
    bench.add_argument("--arm", action="store_true", help="also time the closed loop on the arm")
    bench.add_argument("--json", type=Path, help="also write the rows, the CPU, its cores and "
                       "the library versions to this file")
    return p


_T_EPOCH = time.time()  # the progress lines' time origin (a log record's ``created``)




_PROGRESS_LOG = logging.getLogger(f"{__package__}.progress")  # robot_safety.progress


def _progress(line: str) -> None:
    """A progress line: logged at :data:`PROGRESS`, shown unless ``-q`` or a higher level."""
    _PROGRESS_LOG.log(PROGRESS, line)


def _progress_fn() -> Callable[[str], None] | None:
    """:func:`_progress`, or None when progress lines are not shown (nothing to compute)."""
    return _progress if _PROGRESS_LOG.isEnabledFor(PROGRESS) else None


class _ProgressHandler(logging.Handler):
    """Progress lines on the current ``sys.stderr``, after the command's elapsed time."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            print(f"  [{record.created - _T_EPOCH:7.1f} s] {record.getMessage()}",
                  file=sys.stderr, flush=True)
        except Exception:  # a log line never ends the command
            self.handleError(record)


def log_level(args: argparse.Namespace) -> int:
    """The level ``-v`` / ``-q`` / ``--log-level`` ask for (default :data:`PROGRESS`).

    Raises:
        InputError: more than one of them is given.
    """
    given = [flag for flag, on in (("-v", args.verbose), ("-q", args.quiet),
                                   ("--log-level", args.log_level)) if on]
    if len(given) > 1:
        raise InputError(f"{' and '.join(given)}: give one of -v, -q and --log-level")
    if args.log_level:
        return LOG_LEVELS[args.log_level]
    if args.quiet:
        return logging.ERROR
    return logging.INFO if args.verbose else PROGRESS


def _configure_logging(level: int) -> Callable[[], None]:
    """Log robot_safety's records at ``level`` and up to stderr; returns the undo.

    Progress lines (:data:`PROGRESS`) have their own handler, with the elapsed time; other
    libraries log their warnings and errors only (their errors only with ``-q``).
    """
    logging.basicConfig(format="%(levelname)s %(name)s: %(message)s")
    root, package = logging.getLogger(), logging.getLogger("robot_safety")
    before = (root.level, package.level, _PROGRESS_LOG.propagate)
    root.setLevel(max(level, logging.WARNING))
    package.setLevel(level)
    handler = _ProgressHandler()
    _PROGRESS_LOG.addHandler(handler)
    _PROGRESS_LOG.propagate = False

    def undo() -> None:
        _PROGRESS_LOG.removeHandler(handler)
        root.setLevel(before[0])
        package.setLevel(before[1])
        _PROGRESS_LOG.propagate = before[2]

    return undo


def _cmd_list() -> int:
    print("bundled configs:")
    import textwrap

    for name, path in bundled_configs().items():
        header = []
        for line in path.read_text(encoding="utf-8").splitlines():
            if not line.startswith("#"):
                break
            header.append(line.lstrip("# ").strip())
        print(textwrap.fill(" ".join(header), width=100, initial_indent=f"  {name:<14} ",
                            subsequent_indent=" " * 17, break_on_hyphens=False))
    from robot_safety.registry import FILTERS, PLANTS, ROBOTS

    print("filters:")
    width = max(map(len, FILTERS), default=8)
    for filt in FILTERS.entries():
        print(f"  {filt.name:<{width}} {filt.description}")
    print("plants:")
    for plant in PLANTS.entries():
        print(f"  {plant.name:<10} {plant.description}")
    print("robots (arm.robot, robot-safety list --robots; or any example-robot-data name with "
          "arm.frame, or arm.urdf):")
    for robot in ROBOTS.entries():
        print(f"  {robot.name:<8} {robot.description}")
    return 0


def _cmd_list_robots() -> int:
    from robot_safety.robot import ROBOTS

    print("robots (arm.robot); their contact frame (z: the tool axis) and start posture arm.q0 "
          "[rad], one value per joint:")
    for name, spec in ROBOTS.items():
        if spec.q0:
            q0 = f"[{', '.join(f'{v:g}' for v in spec.q0)}]"
        else:  # shown for the default plane (normal +z) and start point
            from robot_safety.ik import find_start_posture
            from robot_safety.robot import angles_from_configuration, load_arm

            arm = load_arm(name)
            found = find_start_posture(arm, spec.frame, (0.0, 0.0, 1.0))
            angles = angles_from_configuration(arm.model, found.q)
            q0 = (f"none: found by inverse kinematics (default plane and start point: "
                  f"[{', '.join(f'{v:.4f}' for v in angles)}])")
        print(f"  {name:<8} {spec.description}\n{'':11}frame {spec.frame}\n{'':11}q0    {q0}")
    print("any other example-robot-data robot (arm.robot) or URDF (arm.urdf): give arm.frame; "
          "without arm.q0 the start posture is found by inverse kinematics (arm.tcp_start)")
    return 0


def _cores() -> int:
    """The CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        return os.cpu_count() or 1


def _cmd_scenario(args: argparse.Namespace) -> int:
    from robot_safety.config import resolve_config_path
    from robot_safety.fileio import shown
    from robot_safety.report import format_table
    from robot_safety.runner import default_out_dir, run_scenario

    cfg = load_config(args.config, args.overrides)
    if args.command == "run":
        filters = [args.filter]
    else:
        filters = args.filters or list(cfg.filters)
    out = args.out or default_out_dir(cfg)
    if not args.quiet_output:
        print(f"{shown(cfg.scenario)} ({cfg.plant}, barrier={cfg.filter.barrier}): "
              f"{', '.join(filters)} -> {shown(out)}", flush=True)
    jobs = 1
    if args.command == "compare":
        jobs = args.jobs or max(1, min(len(filters), _cores()))
    summary = run_scenario(cfg, filters, out, seed=args.seed, progress=_progress_fn(),
                           overrides=args.overrides, command=["robot-safety", *args.argv],
                           force=args.force, jobs=jobs,
                           config_path=resolve_config_path(args.config)).summary
    print(format_table(summary))
    print(f"wrote {out / 'summary.json'} and {out / 'report.html'}")
    broken = {n: e for n, e in summary["filters"].items() if e.get("diverged")}
    if broken:
        name, entry = next(iter(broken.items()))
        print(f"robot-safety: error: {name} {entry.get('diverged_reason')}; the run is not "
              f"valid (check the scenario's noise, friction, stiffness, step and initial-state "
              f"keys)", file=sys.stderr)
        return 1
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    from robot_safety.fileio import shown
    from robot_safety.replay import load_replay_trajectory, write_replay

    out = args.out or args.trajectory.with_name("replay.html")
    if out.suffix.lower() not in (".html", ".htm"):
        raise RobotSafetyError(f"--out '{shown(out)}': the replay is an HTML page; give a .html "
                               f"path")
    if out.is_dir():
        raise RobotSafetyError(f"--out '{shown(out)}' is a folder; give a .html file path")
    if (out.exists() or out.is_symlink()) and not args.force:
        raise RobotSafetyError(f"--out '{shown(out)}' exists: give a new file, or --force to "
                               f"overwrite it")
    traj = load_replay_trajectory(args.trajectory)
    name = traj.filter or "trajectory"
    title = f"{traj.scenario}: {name}" if traj.scenario else str(args.trajectory)
    path = write_replay({name: traj}, out, fps=args.fps, title=title)
    print(f"wrote {path}")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from robot_safety.export import export_run_mcap

    result = export_run_mcap(args.run_dir, args.mcap, force=args.force,
                             time_origin=args.time_origin)
    print(f"wrote {result.path} ({result.messages} messages on {len(result.topics)} topics)")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from robot_safety.fileio import shown
    from robot_safety.runner import MAX_FOLDER_NAME
    from robot_safety.sweep import Study, parse_vary, run_sweep, validate_study
    from robot_safety.sweep.report import filter_verdict

    cfg = load_config(args.config, args.overrides)
    vary = {**parse_vary(cfg.sweep.vary), **parse_vary(args.vary)}  # --vary replaces a key
    runs = args.runs or cfg.sweep.runs
    if not runs:
        raise ConfigError("--runs: give the number of runs (or set sweep.runs in the config)")
    seed = cfg.sweep.seed if args.seed is None else args.seed
    study = Study(config=args.config, overrides=tuple(args.overrides),
                  vary=tuple((k, str(d)) for k, d in vary.items()),
                  filters=tuple(args.filters or cfg.filters), seed=seed, runs=runs)
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", cfg.scenario).strip("._")[:MAX_FOLDER_NAME]
    out = args.out or Path("runs") / f"sweep-{name or 'scenario'}-{time.strftime('%Y%m%d-%H%M%S')}"
    validate_study(study, _progress_fn())
    if not args.quiet_output:
        print(f"sweep {shown(cfg.scenario)}: {study.runs} runs x {', '.join(study.filters)} "
              f"-> {shown(out)}", flush=True)
    summary = run_sweep(study, out, workers=args.workers, address=args.address,
                        progress=_progress_fn(), validated=True,
                        command=["robot-safety", *args.argv])
    width = max(map(len, summary["filters"]), default=8)
    empty = []
    for name, s in summary["filters"].items():
        lo, hi = s["p_violation_ci95"]
        p = "-" if s["p_violation"] is None else f"{s['p_violation']:.3f}"
        print(f"  {name:<{width}} violating runs {s['violating_runs']}/{s['valid_runs']} valid (of "
              f"{s['runs']}), P(violation) {p} [95% CI {lo:.3f}, {hi:.3f}], incomplete "
              f"{s['incomplete_runs']}, diverged {s['diverged_runs']}, invalid "
              f"{s['invalid_runs']}, no contact {s['no_contact_runs']}")
        if not s["valid_runs"]:
            empty.append(f"{name} ({filter_verdict(s)[1]})")
    print(f"wrote {out / 'runs.csv'}, {out / 'sweep.json'} and {out / 'sweep_report.html'}")
    if empty:
        print(f"robot-safety: error: {'; '.join(empty)}: the study says nothing about their "
              f"safety (check the scenario's noise, fault, stiffness and initial-state keys)",
              file=sys.stderr)
        return 1
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from robot_safety.bench import format_bench, run_bench

    if args.json is not None and args.json.is_dir():
        raise RobotSafetyError(f"--json '{args.json}' is a folder; give a file path")
    rows = run_bench(points=args.points, steps=args.steps, arm=args.arm)
    print(format_bench(rows))
    if args.json is not None:
        from robot_safety.bench import bench_json
        from robot_safety.fileio import write_text_atomic

        write_text_atomic(args.json, json.dumps(bench_json(rows), indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0


def _terminate(signum: int, frame: object) -> None:
    """SIGTERM ends a run like Ctrl-C: what finished is written, temporary files removed."""
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    try:
        level = log_level(args)
    except InputError as exc:
        print(f"robot-safety: error: {exc}", file=sys.stderr)
        return 2
    args.quiet_output = level > PROGRESS  # the result only: no header line either
    undo = _configure_logging(level)
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return _dispatch(args)
    finally:
        signal.signal(signal.SIGTERM, previous)
        undo()


def _dispatch(args: argparse.Namespace) -> int:
    """Run the subcommand; map errors to exit codes (one line each, except internal ones)."""
    try:
        if args.command == "list":
            if args.keys:
                from robot_safety.config import config_reference

                print(config_reference(), end="")
                return 0
            if args.robots:
                return _cmd_list_robots()
            return _cmd_list()
        if args.command in ("run", "compare"):
            return _cmd_scenario(args)
        if args.command == "replay":
            return _cmd_replay(args)
        if args.command == "export":
            return _cmd_export(args)
        if args.command == "sweep":
            return _cmd_sweep(args)
        if args.command == "bench":
            return _cmd_bench(args)
    except RobotSafetyError as exc:
        print(f"robot-safety: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away (e.g. `| head`): nothing more to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:  # the disk or the OS refused a write: nothing half-written remains
        where = f" '{exc.filename}'" if getattr(exc, "filename", None) else ""
        print(f"robot-safety: error: cannot write{where}: {exc.strerror or exc}",
              file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        if args.command == "sweep":
            print("robot-safety: interrupted; the finished runs are in runs.csv: the same "
                  "command resumes the sweep", file=sys.stderr)
        else:
            print("robot-safety: interrupted; the finished filters are in the output folder "
                  "(summary.json says \"interrupted\": true)", file=sys.stderr)
        return 130
    except Exception as exc:  # internal error: keep the traceback for a bug report
        traceback.print_exc()
        print(f"robot-safety: internal error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
