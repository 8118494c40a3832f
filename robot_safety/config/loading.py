"""Loading a scenario in layers: defaults, then a TOML file, then ``--set KEY=VALUE`` overrides.

Also the bundled configs, the upgrade of earlier versions' names, the plant's own sections and
the checks that involve several keys.
"""

from __future__ import annotations

import copy
import dataclasses
import errno
import math
import os
import re
import stat
import sys
from importlib import resources
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

from robot_safety.config.fields import _shown_name, build_section
from robot_safety.config.schema import MAX_STEPS, ScenarioConfig, registered_sections
from robot_safety.errors import ConfigError, did_you_mean
from robot_safety.registry import FILTERS, PLANTS


def bundled_configs() -> dict[str, Path]:
    """Names and paths of the configs shipped with the package."""
    root = resources.files("robot_safety") / "configs"
    out: dict[str, Path] = {}
    for entry in root.iterdir():
        if entry.name.endswith(".toml"):
            out[entry.name[: -len(".toml")]] = Path(str(entry))
    return dict(sorted(out.items()))


def check_filter_name(name: str, where: str) -> None:
    """Raise :class:`~robot_safety.errors.ConfigError` for a name that is not a registered filter.

    ``where`` is the key or flag that gave it (``"filters"``, ``"--filter"``).
    """
    FILTERS.check(name, where)


#: Largest config file read (a scenario is a few kB of TOML).
MAX_CONFIG_BYTES: int = 2**20

_FILE_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
               (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
               (stat.S_ISSOCK, "a socket"))



def resolve_config_path(name_or_path: str) -> Path:
    """A bundled config name or a TOML path -> an existing regular file's path.

    Raises:
        ConfigError: an unknown name, or a path that is missing, too long, a symbolic link
            loop, or not a regular file (a folder, a FIFO, a device: named as such).
    """
    bundled = bundled_configs()
    if name_or_path in bundled:
        return bundled[name_or_path]
    path = Path(name_or_path)
    shown = _shown_name(name_or_path)
    try:
        info = os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        info = None
    except OSError as exc:
        cause = {errno.ELOOP: "is a loop of symbolic links",
                 errno.ENAMETOOLONG: "is too long a path",
                 errno.EACCES: "cannot be read (permission denied)"}.get(
            exc.errno or 0, f"cannot be read ({exc.strerror or exc})")
        raise ConfigError(f"config '{shown}' {cause}") from None
    except ValueError:  # a NUL character
        raise ConfigError(f"config '{shown}' is not a usable path") from None
    if info is not None:
        if stat.S_ISREG(info.st_mode):
            return path
        kind = next((name for test, name in _FILE_KINDS if test(info.st_mode)), "not a file")
        raise ConfigError(f"config '{shown}' is {kind}, not a TOML file")
    if path.is_symlink():
        raise ConfigError(f"config '{shown}' is a dangling symbolic link")
    if path.suffix == ".toml" or "/" in name_or_path:
        raise ConfigError(f"config file '{shown}' does not exist")
    if len(name_or_path) > 80:
        raise ConfigError(f"unknown config '{shown}' (bundled: {', '.join(bundled)}; or give a "
                          f"path to a .toml file)")
    raise ConfigError(
        f"unknown config '{name_or_path}'{did_you_mean(name_or_path, bundled)} (bundled: "
        f"{', '.join(bundled)}; or give a path to a .toml file)"
    )


def load_config(name_or_path: str, overrides: list[str] | None = None) -> ScenarioConfig:
    """Load a scenario: defaults, then the TOML file, then ``KEY=VALUE`` overrides.

    Args:
        name_or_path: a bundled config name (see :func:`bundled_configs`) or a TOML path.
        overrides: ``--set`` items such as ``"contact.true.n=1.5"`` (value parsed as TOML).

    Raises:
        ConfigError: on a missing file, a TOML syntax error, an unknown key, a wrong type or a
            non-physical value; the message names the key path.
    """
    path = resolve_config_path(name_or_path)
    shown = _shown_name(str(path))
    try:
        with path.open("rb") as fh:
            raw = fh.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"cannot read config '{shown}': {exc.strerror or exc}") from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(f"config '{shown}' is larger than {MAX_CONFIG_BYTES // 2**20} MiB; a "
                          f"scenario config is a small TOML file")
    if raw.startswith(b"\xef\xbb\xbf"):
        raise ConfigError(f"{shown}: starts with a UTF-8 byte-order mark (BOM, bytes EF BB BF), "
                          f"which TOML does not allow: save the file as UTF-8 without a BOM")
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{shown}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{shown}: not a UTF-8 text file (byte {exc.start}): a config is "
                          f"TOML text") from None
    except RecursionError:
        raise ConfigError(f"{shown}: tables or arrays are nested too deeply for a config")\
            from None
    data = _upgrade(data)
    items: list[tuple[str, int, Any]] = []  # list items, "path[i]=value", after the rest
    for item in overrides or []:
        key, value = _parse_override(item)
        if key == "panda" or key.startswith("panda."):  # the 0.1 name of [arm]
            key = "arm" + key[len("panda"):]
        if key == "plant" and value == "panda":
            value = "arm"
        m = INDEXED_KEY.match(key)
        if m:
            items.append((m.group(1), int(m.group(2)), value))
        else:
            _set_dotted(data, key, value)
    if "scenario" not in data:
        data["scenario"] = path.stem
    if items:
        _set_items(data, items)
    return build_config(data)


#: A list item's key, ``path[i]`` (``--set arm.plane.normal[0]=0.2``).
INDEXED_KEY = re.compile(r"^(.*)\[(\d+)\]$")

#: What :func:`config_node` returns for a path that names no key.
MISSING: Any = object()


def config_node(cfg: ScenarioConfig, path: str) -> Any:
    """The value at the dotted ``path`` of a scenario, or :data:`MISSING`.

    A registered section is found by its name; only a section's fields are followed (a
    number's attributes are no keys).
    """
    node: Any = cfg
    for part in path.split("."):
        if isinstance(node, ScenarioConfig) and part in node.extensions:
            node = node.extensions[part]
        elif dataclasses.is_dataclass(node) and hasattr(node, part):
            node = getattr(node, part)
        else:
            return MISSING
    return node


def _set_items(data: dict[str, Any], items: list[tuple[str, int, Any]]) -> None:
    """Replace item ``i`` of the list at ``path`` for each ``(path, i, value)``.

    The list's other items are kept: the file's and the other overrides', or the key's default.
    """
    base = build_config(copy.deepcopy(data))
    lists: dict[str, list[Any]] = {}  # each list with its items replaced so far
    for path, index, value in items:
        shown = _shown_name(f"{path}[{index}]")
        node = config_node(base, path)
        if node is MISSING:
            raise ConfigError(f"--set {shown}: '{_shown_name(path)}' is not a key of this "
                              f"scenario")
        if not isinstance(node, list):
            raise ConfigError(f"--set {shown}: '{_shown_name(path)}' is not a list (set it "
                              f"whole: {_shown_name(path)}=VALUE)")
        if index >= len(node):
            raise ConfigError(f"--set {shown}: '{_shown_name(path)}' has {len(node)} items "
                              f"(index 0 to {len(node) - 1})")
        current = lists.setdefault(path, list(node))
        current[index] = value
        _set_dotted(data, path, list(current))


def build_config(data: dict[str, Any]) -> ScenarioConfig:
    """Build and validate a :class:`ScenarioConfig` from a nested dict.

    The tables of registered sections (:func:`~robot_safety.config.schema.registered_sections`)
    are built like the schema's, into ``cfg.extensions`` (read with :meth:`ScenarioConfig.section`).
    Configs of version 0.1 (``plant = "panda"`` and a ``[panda]`` section) are read as
    ``plant = "arm"`` with ``[arm]``, the Panda being the default robot.
    """
    data = _upgrade(data)
    _check_plant_sections(data)
    sections = registered_sections()
    schema_data = {k: v for k, v in data.items() if k not in sections}
    cfg = build_section(ScenarioConfig, schema_data, "", also=tuple(sections))
    if sections:
        cfg = dataclasses.replace(cfg, extensions={
            name: build_section(cls, data.get(name, {}), f"{name}.")
            for name, cls in sections.items()})
    _cross_check(cfg)
    if cfg.arm.urdf:  # absolute: the run's record and its trajectories name the file itself
        cfg = dataclasses.replace(cfg, arm=dataclasses.replace(
            cfg.arm, urdf=os.path.abspath(cfg.arm.urdf),
            package_dirs=[os.path.abspath(d) for d in cfg.arm.package_dirs]))
    return cfg


def _check_plant_sections(data: dict[str, Any]) -> None:
    """Only the chosen plant's sections and keys may be given: others would be ignored.

    A plant's sections and replaced keys are its registry entry's (``Entry.sections``,
    ``Entry.replaces``).
    """
    plant = data.get("plant", ScenarioConfig.__dataclass_fields__["plant"].default)
    if isinstance(plant, str) and plant not in PLANTS:  # the plant first: its sections follow
        raise ConfigError(f"plant: '{_shown_name(plant)}' is not allowed"
                          f"{did_you_mean(plant, PLANTS)} (allowed: {', '.join(PLANTS)})")
    mine = PLANTS.entry(plant) if isinstance(plant, str) else None
    own = mine.sections if mine is not None else ()
    for other in PLANTS.entries():
        for section in other.sections:
            if section not in own and section in data and isinstance(data[section], dict):
                raise ConfigError(f"{section}: this scenario's plant is '{plant}', and the "
                                  f"[{section}] section applies to plant = '{other.name}' only "
                                  f"(remove it, or set plant = '{other.name}')")
    for key, instead in (mine.replaces if mine is not None else {}).items():
        node: Any = data
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        if node is not None:
            raise ConfigError(f"{key}: does not apply to plant = '{plant}' ({instead})")


#: Keys of earlier versions -> their names now (section, key) -> (section, key).
_RENAMED: dict[tuple[str, str], tuple[str, str]] = {
    ("learning", "stop_window"): ("fallback", "window"),
    ("learning", "stop_sigmas"): ("fallback", "sigmas"),
    ("learning", "stop_margin"): ("fallback", "guard_margin"),
}


def _upgrade(data: dict[str, Any]) -> dict[str, Any]:
    """Map earlier names onto today's.

    The 0.1 names ``plant = "panda"`` and ``[panda]`` become ``plant = "arm"`` and ``[arm]``;
    the learning loop's stop rules (``learning.stop_*``) are the fallback's monitor now
    (``fallback.window``, ``fallback.sigmas``, ``fallback.guard_margin``).
    """
    for (old_sec, old_key), (new_sec, new_key) in _RENAMED.items():
        section = data.get(old_sec)
        if isinstance(section, dict) and old_key in section:
            data = dict(data)
            data[old_sec] = {k: v for k, v in section.items() if k != old_key}
            target = data.get(new_sec, {})
            if not isinstance(target, dict):
                raise ConfigError(f"{new_sec}: expected a table")
            data[new_sec] = {new_key: section[old_key], **target}  # the new name wins
    if data.get("plant") != "panda" and "panda" not in data:
        return data
    data = dict(data)
    if data.get("plant") == "panda":
        data["plant"] = "arm"
    if "panda" in data:
        section, arm = data.pop("panda"), data.get("arm", {})
        if not isinstance(section, dict) or not isinstance(arm, dict):
            raise ConfigError("panda: expected a table (the 0.1 name of [arm])")
        data["arm"] = _merged({"robot": "panda", **section}, arm)  # [arm] keys win
    return data


def _merged(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in top.items():
        out[key] = (_merged(out[key], value) if isinstance(value, dict)
                    and isinstance(out.get(key), dict) else value)
    return out


def _parse_override(item: str) -> tuple[str, Any]:
    if "=" not in item:
        raise ConfigError(f"--set '{item}': expected KEY=VALUE, e.g. contact.true.n=1.5")
    key, raw = item.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(f"--set '{_shown_name(item)}': empty key")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # bare words are strings: --set filter.barrier=measured
    except RecursionError:
        raise ConfigError(f"--set {_shown_name(key)}: the value is nested too deeply") from None
    return key, value


def _set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    node = data
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"--set {_shown_name(key)}: '{_shown_name(part)}' is a value, "
                              f"not a table")
        node = child
    node[parts[-1]] = value


#: Longest scenario name (it names output folders and titles pages).
MAX_SCENARIO_NAME: int = 200


def _cross_check(cfg: ScenarioConfig) -> None:
    """Checks that involve several keys."""
    if len(cfg.scenario) > MAX_SCENARIO_NAME:
        raise ConfigError(f"scenario: a name of {len(cfg.scenario)} characters; at most "
                          f"{MAX_SCENARIO_NAME}")
    if not cfg.filters:
        raise ConfigError("filters: the list is empty; give at least one filter (robot-safety "
                          "list names them)")
    for i, name in enumerate(cfg.filters):
        check_filter_name(name, "filters")
        if name in cfg.filters[:i]:
            raise ConfigError(f"filters: '{name}' is given twice")
    if cfg.plant not in PLANTS:
        raise ConfigError(f"plant: '{cfg.plant}' is not allowed{did_you_mean(cfg.plant, PLANTS)}"
                          f" (allowed: {', '.join(PLANTS)})")
    p = cfg.profile
    if len(p.times) != len(p.forces) or len(p.times) < 1:
        raise ConfigError(f"profile.times and profile.forces must have the same non-zero length "
                          f"(got {len(p.times)} and {len(p.forces)})")
    if any(b < a for a, b in zip(p.times, p.times[1:], strict=False)):
        raise ConfigError(f"profile.times must be non-decreasing, got {p.times}")
    if any(f > 0.0 for f in p.forces):
        raise ConfigError(f"profile.forces: a pressing force is negative (the "
                          f"sign convention: f_c <= 0 when pressing), got {p.forces}")
    if cfg.sim.duration < cfg.sim.dt:
        raise ConfigError(f"sim.duration ({cfg.sim.duration} s) is shorter than one control "
                          f"period sim.dt ({cfg.sim.dt} s)")
    if cfg.sim.n_steps > MAX_STEPS:
        raise ConfigError(f"sim.duration / sim.dt = {cfg.sim.n_steps} control steps per episode "
                          f"exceeds {MAX_STEPS}: lengthen sim.dt or shorten sim.duration")
    if cfg.filter.u_min >= cfg.filter.u_max:
        raise ConfigError(f"filter.u_min ({cfg.filter.u_min}) must be < filter.u_max "
                          f"({cfg.filter.u_max})")
    a = cfg.adaptation
    for i, (lo, hi) in enumerate(zip(a.theta_min, a.theta_max, strict=True)):
        if lo > hi:
            raise ConfigError(f"adaptation.theta_min[{i}] ({lo}) > adaptation.theta_max[{i}] "
                              f"({hi})")
    theta0 = (cfg.contact.model.k, cfg.contact.model.b)
    for i, (lo, hi) in enumerate(zip(a.theta_min, a.theta_max, strict=True)):
        if not lo <= theta0[i] <= hi:
            key = ("contact.model.k", "contact.model.b")[i]
            raise ConfigError(f"{key} = {theta0[i]} lies outside the parameter box "
                              f"adaptation.theta_min/max [{lo}, {hi}]")
    if any(g <= 0.0 for g in a.gamma):
        raise ConfigError(f"adaptation.gamma must be positive, got {a.gamma}")
    if cfg.contact.true.law == "kelvin_voigt" and cfg.contact.true.n != 1.0:
        raise ConfigError("contact.true.n is a Hunt-Crossley exponent; with law = "
                          "'kelvin_voigt' it must be 1.0 (or set contact.true.law = "
                          "'hunt_crossley')")
    for key in (fld.name for fld in dataclasses.fields(cfg.baselines)):  # every margin
        margin = getattr(cfg.baselines, key)
        if margin >= -cfg.f_limit:
            raise ConfigError(f"baselines.{key} = {margin:g} N must be below |f_limit| = "
                              f"{-cfg.f_limit:g} N (the margin is inside the limit)")
    norm = math.sqrt(sum(c * c for c in cfg.arm.plane.normal))
    if norm < 1e-9:
        raise ConfigError(f"arm.plane.normal has zero length: {cfg.arm.plane.normal}")
    if cfg.arm.tcp_start and len(cfg.arm.tcp_start) != 3:
        raise ConfigError(f"arm.tcp_start: expected 3 values (x, y, z [m]), got "
                          f"{len(cfg.arm.tcp_start)}: {cfg.arm.tcp_start!r}")
    if cfg.arm.tcp_start and cfg.arm.q0:
        raise ConfigError("arm.tcp_start: the start posture is arm.q0 or found by inverse "
                          "kinematics at arm.tcp_start; give one of them, not both")
