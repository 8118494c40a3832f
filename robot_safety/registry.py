"""Registries of named parts: filters, solvers, plants, contact laws and robots, in one shape.

A :class:`Registry` maps a name of the config (``filters``, ``filter.solver``, ``plant``,
``contact.true.law``, ``arm.robot``) to an :class:`Entry`: the class or factory, a one-line
description, its capabilities (``learns``, ``is_socp``, ...) and the config section it owns, so
nothing else needs to know the name exists. An entry is added with :meth:`Registry.register`,
as a call or a decorator, from the module that defines the part.

This module is the ground floor: it imports nothing of the package but :mod:`robot_safety.errors`.
The config loader asks the registries here; filters, plants and contact laws register into
them. Each registry names, as a string, the module that registers the bundled entries (its
``provider``); the first question to the registry imports it, so a lookup never misses a bundled
name whatever was imported before.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Generic, TypeVar

from robot_safety.errors import ConfigError, UnknownNameError, did_you_mean

if TYPE_CHECKING:
    from robot_safety.contact import ContactLawBuilder
    from robot_safety.filters.registry import Builder
    from robot_safety.plants.base import AxisPlant
    from robot_safety.robot import RobotSpec
    from robot_safety.solvers import SolverFactory

T = TypeVar("T")
_MISSING: Any = object()


@dataclass(frozen=True)
class Entry(Generic[T]):
    """A registered name: the whole story of it.

    Attributes:
        name: the name a config gives (``filters = ["cbf"]``, ``plant = "arm"``, ...).
        target: the class or factory, or ``"module:attribute"`` imported on first use (a plant
            whose module pulls in a heavy optional dependency).
        description: one line for ``robot-safety list``.
        capabilities: what it can do, from its registry's allowed set (a filter's ``learns``,
            ``is_socp``, ``certified``; a solver's ``is_socp``).
        section: the config section it owns (``""``: none), a TOML table ``[section]``.
        config: the frozen dataclass of that section (fields made with
            :func:`robot_safety.config.setting`), validated like the bundled sections.
        reads: the config sections it reads (a plant: default ``(section,)``); a plant's
            sections may be given only when it is the scenario's plant.
        replaces: keys of those sections it does not read -> what it reads instead (given
            keys are refused with that text).
    """

    name: str
    target: T | str
    description: str = ""
    capabilities: frozenset[str] = frozenset()
    section: str = ""
    config: type | None = None
    reads: tuple[str, ...] = ()
    replaces: Mapping[str, str] = field(default_factory=dict)

    def has(self, capability: str) -> bool:
        """Whether the entry declares ``capability``."""
        return capability in self.capabilities

    @property
    def sections(self) -> tuple[str, ...]:
        """The config sections it reads (``reads``, else its own section, else none)."""
        if self.reads:
            return self.reads
        return (self.section,) if self.section else ()

    def load(self) -> T:
        """The class or factory (a ``"module:attribute"`` target imported now)."""
        if not isinstance(self.target, str):
            return self.target
        module, _, attr = self.target.partition(":")
        return getattr(importlib.import_module(module), attr)  # type: ignore[no-any-return]


class Registry(Mapping[str, T]):
    """Names of one kind -> their entries, in a stated order, then in registration order.

    As a mapping, ``registry[name]`` is the registered class or factory (imported on first use)
    and iteration gives the names; :meth:`entry` gives the whole record. An unknown name raises
    :class:`~robot_safety.errors.UnknownNameError` (a ``ConfigError`` and a ``KeyError``) naming
    the config key, what was given, the nearest name and every allowed one.

    Args:
        kind: what a name names, for messages (``"filter"``).
        key: the config key that takes the names (``"filters"``).
        provider: the module registering the bundled entries, imported on first use.
        order: names that come first, in this order (if registered); the others follow in
            the order they registered.
        capabilities: the capabilities an entry may declare.
    """

    def __init__(self, kind: str, *, key: str, provider: str | None = None,
                 order: Iterable[str] = (), capabilities: Iterable[str] = ()) -> None:
        self.kind = kind
        self.key = key
        self.provider = provider
        self.order = tuple(order)
        self.capabilities = frozenset(capabilities)
        self._entries: dict[str, Entry[T]] = {}
        self._loaded = provider is None

    # ------------------------------------------------------------------ registering

    def register(self, name: str, target: T | str | None = None, *, description: str = "",
                 capabilities: Iterable[str] = (), section: str = "",
                 config: type | None = None, reads: Iterable[str] = (),
                 replaces: Mapping[str, str] | None = None) -> Any:
        """Register ``target`` as ``name`` (replacing an entry of that name, in its place).

        Called without ``target`` it is a decorator: ``@REGISTRY.register("name", ...)``
        registers the decorated class or function and returns it unchanged.

        Args:
            name: the name a config gives.
            target: the class or factory, or ``"module:attribute"``.
            description: one line for ``robot-safety list``.
            capabilities: names from this registry's allowed capabilities.
            section: the config section it owns (default: ``name`` when ``config`` is given).
            config: the frozen dataclass of that section (every field with a default).
            reads: the config sections it reads (default: its own).
            replaces: keys of those sections it does not read -> what it reads instead.

        Raises:
            ConfigError: an empty name, an unknown capability, or a ``config`` that is not a
                frozen dataclass whose fields all have defaults.
        """
        if target is None:
            def decorate(obj: Any) -> Any:
                self.register(name, obj, description=description, capabilities=capabilities,
                              section=section, config=config, reads=reads, replaces=replaces)
                return obj
            return decorate
        if not isinstance(name, str) or not name:
            raise ConfigError(f"{self.kind} registry: a name must be a non-empty string, got "
                              f"{name!r}")
        caps = frozenset(capabilities)
        for cap in sorted(caps - self.capabilities):
            allowed = ", ".join(sorted(self.capabilities)) or "none"
            raise ConfigError(f"{self.kind} '{name}': unknown capability '{cap}'"
                              f"{did_you_mean(cap, self.capabilities)} (allowed: {allowed})")
        if config is not None:
            _check_section_class(config, f"{self.kind} '{name}'")
            section = section or name
        elif section:
            raise ConfigError(f"{self.kind} '{name}': section '{section}' needs its dataclass "
                              f"(config=...)")
        self._load_provider()  # a bundled entry never replaces one registered from outside
        self._entries[name] = Entry(name, target, description, caps, section, config,
                                    tuple(reads), dict(replaces or {}))
        return target

    def unregister(self, name: str) -> Entry[T]:
        """Remove ``name`` and return its entry.

        Raises:
            UnknownNameError: ``name`` is not registered.
        """
        entry = self.entry(name)
        del self._entries[name]
        return entry

    def pop(self, name: str, default: Any = _MISSING) -> Any:
        """Remove ``name``; return its target (``default`` if not registered, when given)."""
        if name not in self and default is not _MISSING:
            return default
        return self.unregister(name).target

    # ------------------------------------------------------------------ looking up

    def entry(self, name: str, key: str | None = None) -> Entry[T]:
        """The entry of ``name``.

        Raises:
            UnknownNameError: not registered; the message names ``key`` (default: this
                registry's config key), the nearest name and every allowed one.
        """
        self._load_provider()
        found = self._entries.get(name) if isinstance(name, str) else None
        if found is None:
            names = self.names()
            shown = name if not isinstance(name, str) or len(name) <= 80 else \
                f"{name[:40]}…{name[-30:]}"
            raise UnknownNameError(f"{key or self.key}: unknown {self.kind} '{shown}'"
                                   f"{did_you_mean(str(name), names)} (allowed: "
                                   f"{', '.join(names) or 'none registered'})")
        return found

    def check(self, name: str, key: str | None = None) -> None:
        """Raise :class:`~robot_safety.errors.UnknownNameError` if ``name`` is not registered."""
        self.entry(name, key)

    def __getitem__(self, name: str) -> T:
        """The class or factory registered as ``name`` (a string target imported once)."""
        entry = self.entry(name)
        if isinstance(entry.target, str):
            entry = dataclasses.replace(entry, target=entry.load())
            self._entries[name] = entry
        return entry.target  # type: ignore[return-value]

    def get(self, name: str, default: Any = None) -> Any:  # type: ignore[override]
        """``self[name]``, or ``default`` for an unregistered name."""
        return self[name] if name in self else default

    def __contains__(self, name: object) -> bool:
        self._load_provider()
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        self._load_provider()
        return len(self._entries)

    def names(self, *capabilities: str) -> tuple[str, ...]:
        """The registered names in order (those with every one of ``capabilities``), now."""
        self._load_provider()
        for cap in capabilities:
            if cap not in self.capabilities:
                raise ConfigError(f"{self.kind} registry: unknown capability '{cap}'"
                                  f"{did_you_mean(cap, self.capabilities)}")
        rank = {name: i for i, name in enumerate(self.order)}
        ordered = sorted(self._entries, key=lambda n: rank.get(n, len(rank)))  # stable
        return tuple(n for n in ordered if all(self._entries[n].has(c) for c in capabilities))

    def entries(self) -> tuple[Entry[T], ...]:
        """Every entry, in the order of :meth:`names` (nothing imported)."""
        return tuple(self._entries[n] for n in self.names())

    def sections(self) -> dict[str, type]:
        """The config sections its entries own -> their dataclasses."""
        return {e.section: e.config for e in self.entries() if e.config is not None}

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}: {', '.join(self.names())})"

    def _load_provider(self) -> None:
        if self._loaded:
            return
        self._loaded = True  # first: the provider's own registrations come back here
        try:
            importlib.import_module(self.provider)  # type: ignore[arg-type]
        except BaseException:
            self._loaded = False
            raise


def _check_section_class(cls: Any, who: str) -> None:
    """A section's dataclass must be frozen, with a default for every field."""
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        raise ConfigError(f"{who}: its config must be a dataclass, got {cls!r}")
    if not cls.__dataclass_params__.frozen:  # type: ignore[attr-defined]
        raise ConfigError(f"{who}: its config {cls.__name__} must be a frozen dataclass "
                          f"(@dataclass(frozen=True))")
    for fld in dataclasses.fields(cls):
        if fld.default is dataclasses.MISSING and fld.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{who}: {cls.__name__}.{fld.name} has no default (every key of "
                              f"a section has one)")


#: The paper's filters, in its order: the first names of :data:`FILTERS`, and what ``compare``
#: and ``sweep`` run by default.
PAPER_FILTERS: tuple[str, ...] = ("none", "cbf", "acbf", "racbf", "gpcbf", "gpracbf")

#: The practitioner baselines (docs/method.md §14): listed after the paper's filters.
BASELINE_FILTERS: tuple[str, ...] = ("clip", "saturate", "energy_tank")

#: Safety filters (``filters``, ``--filter``): ``build(FilterContext) -> SafetyFilter``.
FILTERS: Registry[Builder] = Registry(
    "filter", key="filters", provider="robot_safety.filters",
    order=(*PAPER_FILTERS, *BASELINE_FILTERS), capabilities=("learns", "is_socp", "certified"))

#: Backends of the scalar safety problem (``filter.solver``): ``make() -> solve function``.
SOLVERS: Registry[SolverFactory] = Registry(
    "solver", key="filter.solver", provider="robot_safety.solvers", capabilities=("is_socp",))

#: Plants (``plant``): classes taking the scenario, subclassing ``AxisPlant``.
PLANTS: Registry[type[AxisPlant]] = Registry("plant", key="plant",
                                             provider="robot_safety.plants")

#: TRUE contact laws (``contact.true.law``): ``build(cfg.contact.true[, section])``.
CONTACT_LAWS: Registry[ContactLawBuilder] = Registry(
    "contact law", key="contact.true.law", provider="robot_safety.contact")

#: Robots an arm scenario names by ``arm.robot``: their ``RobotSpec``.
ROBOTS: Registry[RobotSpec] = Registry("robot", key="arm.robot", provider="robot_safety.robot")

#: The registries whose entries may own config sections.
SECTION_REGISTRIES: tuple[Registry[Any], ...] = (PLANTS, FILTERS, CONTACT_LAWS, SOLVERS)
