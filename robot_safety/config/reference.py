"""The Markdown reference of every config key (``robot-safety list --keys``)."""

from __future__ import annotations

import dataclasses
import typing

from robot_safety.config.schema import ScenarioConfig, registered_sections


def config_reference() -> str:
    """Markdown reference of every config key: path, type, default, allowed values, meaning.

    The schema's sections first, then the sections of registered plants, filters and contact
    laws (:func:`~robot_safety.config.schema.registered_sections`).
    """
    lines = ["# Configuration keys", "",
             "Every key of a scenario TOML (and of `--set KEY=VALUE`), with its default. Generated "
             "from `robot_safety/config/schema.py` and the sections of registered plants, filters "
             "and contact laws (`robot-safety list --keys`).", "",
             "| key | type | default | allowed | meaning |", "|---|---|---|---|---|"]

    def walk(cls: type, prefix: str) -> None:
        hints = typing.get_type_hints(cls)
        default_obj = cls()
        for fld in dataclasses.fields(cls):
            if fld.metadata.get("registered"):  # the registered sections: listed below
                continue
            tp = hints[fld.name]
            path = f"{prefix}{fld.name}"
            if isinstance(tp, type) and dataclasses.is_dataclass(tp):
                walk(tp, path + ".")
                continue
            meta = fld.metadata
            rules = []
            choices = meta.get("choices")
            if callable(choices):
                choices = choices()
            if choices:
                rules.append(" / ".join(f"`{c}`" for c in choices))
            for key, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
                if meta.get(key) is not None:
                    rules.append(f"{sym} {meta[key]}")
            if meta.get("length"):
                rules.append(f"{meta['length']} values")
            name = getattr(tp, "__name__", str(tp)).replace("typing.", "")
            if typing.get_origin(tp) is list:
                name = f"list[{typing.get_args(tp)[0].__name__}]"
            default = getattr(default_obj, fld.name)
            shown = f'"{default}"' if isinstance(default, str) else (
                str(default).lower() if isinstance(default, bool) else str(default))
            lines.append(f"| `{path}` | {name} | `{shown}` | {', '.join(rules)} | "
                         f"{meta.get('doc', '')} |")

    walk(ScenarioConfig, "")
    for section, cls in registered_sections().items():
        walk(cls, f"{section}.")
    return "\n".join(lines) + "\n"

