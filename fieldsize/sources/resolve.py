"""Which installed source opens an input. Every source plugin (entry-point group `fieldsize.sources`) is
asked in turn whether it accepts what the user typed; the first that does opens it.

The order is the same on every machine: fieldsize's own sources first, then other distributions by
name, each by plugin name. Source modules are imported here only, when an input is resolved. A source
that fails to load, or fails while looking at the input, is reported (a warning, and in the error when
no source accepts the input) and skipped.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from fieldsize import registry
from fieldsize.errors import ConfigError, FieldsizeError, PluginError, SourceError, format_validation_error
from fieldsize.sources.base import Source, SourcePlugin

KIND = "sources"
_DECLARED = ("accepts_description", "replayable", "from_spec")

log = logging.getLogger("fieldsize")


def _resolution_order() -> list[str]:
    dists = registry.distributions(KIND)
    return sorted(dists, key=lambda name: (dists[name] != registry.BUILTIN_DISTRIBUTION, dists[name].lower(), name))


def _load(name: str) -> type[SourcePlugin]:
    cls = registry.load_class(KIND, name).cls
    missing = [attr for attr in _DECLARED if not hasattr(cls, attr)]
    if missing:
        raise PluginError(f"source plugin '{name}' lacks {', '.join(missing)} (SourcePlugin protocol)")
    return cls  # type: ignore[return-value]


def _report(message: str, broken: list[str]) -> None:
    log.warning("warning: %s", message)
    broken.append(message)


def _scan(spec: str) -> tuple[tuple[str, type[SourcePlugin]] | None, list[type[SourcePlugin]], list[str]]:
    """(the first source accepting `spec` with its name, or None; the sources asked before it; broken ones)."""
    asked: list[type[SourcePlugin]] = []
    broken: list[str] = []
    for name in _resolution_order():
        try:
            cls = _load(name)
        except PluginError as exc:
            _report(str(exc), broken)
            continue
        try:
            accepted = bool(cls.accepts(spec))
        except Exception as exc:  # third-party code: a bug in one source must not stop the others
            _report(f"source plugin '{name}' failed on {spec!r}: {type(exc).__name__}: {exc}", broken)
            continue
        if accepted:
            return (name, cls), asked, broken
        asked.append(cls)
    return None, asked, broken


def _either(descriptions: list[str]) -> str:
    if len(descriptions) < 2:
        return "".join(descriptions) or "no source is installed"
    return f"{', '.join(descriptions[:-1])}{',' if len(descriptions) > 2 else ''} or {descriptions[-1]}"


def _not_accepted(spec: str, sources: list[type[SourcePlugin]], broken: list[str]) -> SourceError:
    expected = f"expected {_either([cls.accepts_description for cls in sources])}"
    if broken:
        expected += f"; broken source plugins: {'; '.join(broken)}"
    path = Path(spec).expanduser()
    if not path.exists():
        return SourceError(f"input not found: {spec} ({expected})")
    return SourceError(f"unsupported input '{path.suffix or path.name}': {spec} ({expected})")


def find_source(spec: str) -> type[SourcePlugin] | None:
    """The first installed source that accepts `spec`, or None when none does."""
    chosen, _, _ = _scan(spec)
    return chosen[1] if chosen else None


def _resolve(spec: str) -> tuple[str, type[SourcePlugin]]:
    chosen, asked, broken = _scan(spec)
    if chosen is None:
        raise _not_accepted(spec, asked, broken)
    return chosen


def resolve_source(spec: str) -> type[SourcePlugin]:
    """The source class that opens `spec`. SourceError when no installed source accepts it, listing what
    the installed sources accept."""
    return _resolve(spec)[1]


def open_source(spec: str, **options: Any) -> Source:
    """The source for `spec`, not yet opened; `options` are checked against its `Config` (e.g. serial=...,
    fps=... for 'live')."""
    name, cls = _resolve(spec)
    try:
        config = cls.Config.model_validate(options)
    except ValidationError as exc:
        raise ConfigError(format_validation_error("source.options", exc)) from None
    try:
        return cls.from_spec(spec, config)
    except FieldsizeError:
        raise
    except Exception as exc:
        raise PluginError(f"source plugin '{name}' failed to open {spec}: {type(exc).__name__}: {exc}") from exc
