"""Domain errors. The CLI prints them as one line; everything else lets them propagate."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pydantic import ValidationError


class FieldsizeError(Exception):
    """Base of every error a user can cause and fix (bad input, bad profile, missing file)."""


class ConfigError(FieldsizeError):
    """A profile or a plugin option is invalid. The message starts with the path, e.g. `sampler.options.k`."""


class PluginError(FieldsizeError):
    """A plugin is unknown, cannot be imported, or does not follow its protocol."""


class ModelOutputError(PluginError):
    """A model ran but gave numbers no result can be made of (NaN or infinite outputs); names the model."""


class SourceError(FieldsizeError):
    """An input (recording, folder, camera) is missing, unreadable, truncated or has no usable data."""


class NoCameraError(SourceError):
    """A live camera was asked for and none is connected."""


class SinkError(FieldsizeError):
    """An output (CSV, Rerun recording, manifest) could not be written."""


def format_validation_error(prefix: str, exc: ValidationError) -> str:
    """A pydantic error as `path.to.field: message; ...`, the path under `prefix` (e.g. `sampler.options`)."""
    parts = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in (prefix, *err["loc"]) if p != "")
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown option"
        parts.append(f"{loc}: {msg}")
    return "; ".join(parts)
