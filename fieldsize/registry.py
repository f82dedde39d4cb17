"""Plugin discovery over entry points (groups `fieldsize.<kind>`), lazy and tolerant of broken plugins.

Nothing is imported until a plugin is asked for by name (or `discover` is called to list them all).
Built-in plugins are found the same way as third-party ones: through their distribution's metadata.
"""

from __future__ import annotations

import functools
import logging
import sys
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from pydantic import BaseModel, ValidationError

from fieldsize.errors import ConfigError, PluginError, format_validation_error
from fieldsize.protocols import KINDS


@dataclass(frozen=True)
class PluginInfo:
    kind: str
    name: str
    target: str  # "module:attr"
    distribution: str
    version: str
    cls: type | None = None
    error: str | None = None  # set when the plugin could not be loaded

    @property
    def ok(self) -> bool:
        return self.error is None


def _group(kind: str) -> str:
    if kind not in KINDS:
        raise PluginError(f"unknown plugin kind '{kind}'; kinds are: {', '.join(KINDS)}")
    return f"fieldsize.{kind}"


BUILTIN_DISTRIBUTION = "fieldsize"


@dataclass(frozen=True)
class NameClash:
    """Two or more distributions register one plugin name; `chosen` is the one that is used."""

    kind: str
    name: str
    chosen: str  # "distribution (module:attr)"
    ignored: tuple[str, ...]

    def __str__(self) -> str:
        return (f"{self.kind[:-1]} '{self.name}' is registered by more than one package: using {self.chosen}, "
                f"ignoring {', '.join(self.ignored)}")


def _precedence(ep: EntryPoint) -> tuple[int, str, str]:
    """The built-in distribution first, then others by name: the same choice on every machine, and no
    third-party package silently replaces a built-in plugin."""
    dist = _dist(ep)[0]
    return (0 if dist == BUILTIN_DISTRIBUTION else 1, dist.lower(), ep.value)


def _grouped(kind: str) -> dict[str, list[EntryPoint]]:
    # Reading every distribution's metadata is slow; it only changes with sys.path (tests add fake ones).
    return _grouped_on_path(_group(kind), tuple(sys.path))


@functools.lru_cache(maxsize=32)
def _grouped_on_path(group: str, path: tuple[str, ...]) -> dict[str, list[EntryPoint]]:
    grouped: dict[str, list[EntryPoint]] = {}
    for ep in entry_points(group=group):
        same = grouped.setdefault(ep.name, [])
        if not any(_dist(e) == _dist(ep) and e.value == ep.value for e in same):  # one dist seen twice on sys.path
            same.append(ep)
    return {name: sorted(eps, key=_precedence) for name, eps in grouped.items()}


def _entry_points(kind: str) -> dict[str, EntryPoint]:
    return {name: eps[0] for name, eps in _grouped(kind).items()}


def clashes(kind: str | None = None) -> list[NameClash]:
    """Plugin names that more than one distribution registers, with the one chosen."""
    out = []
    for k in [kind] if kind else list(KINDS):
        for name, eps in sorted(_grouped(k).items()):
            if len(eps) > 1:
                label = [f"{_dist(ep)[0]} ({ep.value})" for ep in eps]
                out.append(NameClash(k, name, label[0], tuple(label[1:])))
    return out


def names(kind: str) -> list[str]:
    """Installed plugin names of a kind, without importing any of them."""
    return sorted(_entry_points(kind))


def distributions(kind: str) -> dict[str, str]:
    """Installed plugin name -> the distribution providing it (the chosen one where names clash), without
    importing any of them."""
    return {name: _dist(ep)[0] for name, ep in _entry_points(kind).items()}


def _dist(ep: EntryPoint) -> tuple[str, str]:
    dist = getattr(ep, "dist", None)
    if dist is None:
        return "unknown", "unknown"
    return dist.metadata["Name"], dist.version


def _check_plugin(kind: str, name: str, obj: Any) -> type:
    protocol, method = KINDS[kind]
    if not isinstance(obj, type):
        raise PluginError(f"{kind[:-1]} plugin '{name}' is not a class")
    config = getattr(obj, "Config", None)
    if not (isinstance(config, type) and issubclass(config, BaseModel)):
        raise PluginError(f"{kind[:-1]} plugin '{name}' has no pydantic Config model")
    if not callable(getattr(obj, method, None)):
        raise PluginError(f"{kind[:-1]} plugin '{name}' has no {method}() method ({protocol.__name__} protocol)")
    return obj


def load_class(kind: str, name: str) -> PluginInfo:
    eps = _entry_points(kind)
    if name not in eps:
        installed = ", ".join(sorted(eps)) or "none"
        raise PluginError(f"unknown {kind[:-1]} '{name}'; installed {kind}: {installed}")
    ep = eps[name]
    for clash in clashes(kind):
        if clash.name == name:
            logging.getLogger("fieldsize").warning("warning: %s", clash)
    dist, version = _dist(ep)
    try:
        obj = ep.load()
    except Exception as exc:  # any import-time failure of third-party code is reported, not raised raw
        raise PluginError(f"{kind[:-1]} plugin '{name}' ({ep.value}) failed to load: {type(exc).__name__}: {exc}") from None
    cls = _check_plugin(kind, name, obj)
    return PluginInfo(kind, name, ep.value, dist, version, cls=cls)


def load(
    kind: str,
    name: str,
    options: dict[str, Any] | None = None,
    where: str | None = None,
    prepare: Callable[[type, dict[str, Any]], dict[str, Any]] | None = None,
) -> Any:
    """Instantiate plugin `name` with validated `options`. `where` prefixes error paths (`sampler.options`).
    `prepare(cls, options)`, when given, returns the options to validate (e.g. paths made absolute)."""
    info = load_class(kind, name)
    assert info.cls is not None
    where = where or f"{kind[:-1]}.options"
    if prepare is not None:
        options = prepare(info.cls, dict(options or {}))
    try:
        config = info.cls.Config.model_validate(options or {})
    except ValidationError as exc:
        raise ConfigError(format_validation_error(where, exc)) from None
    try:
        plugin = info.cls(config)
    except (ConfigError, PluginError):
        raise
    except Exception as exc:
        raise PluginError(f"{kind[:-1]} plugin '{name}' failed to start: {type(exc).__name__}: {exc}") from exc
    plugin.plugin_name = name  # type: ignore[attr-defined]
    plugin.plugin_version = info.version  # type: ignore[attr-defined]
    return plugin


def discover(kinds: list[str] | None = None) -> list[PluginInfo]:
    """Every installed plugin of the given kinds; broken ones come back with `error` set."""
    out: list[PluginInfo] = []
    for kind in kinds or list(KINDS):
        for name, ep in sorted(_entry_points(kind).items()):
            try:
                out.append(load_class(kind, name))
            except PluginError as exc:
                dist, version = _dist(ep)
                out.append(PluginInfo(kind, name, ep.value, dist, version, error=str(exc)))
    return out
