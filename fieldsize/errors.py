"""Domain errors. The CLI prints them as one line; everything else lets them propagate."""


class FieldsizeError(Exception):
    """Base of every error a user can cause and fix (bad input, bad profile, missing file)."""


class ConfigError(FieldsizeError):
    """A profile or a plugin option is invalid. The message starts with the path, e.g. `sampler.options.k`."""


class PluginError(FieldsizeError):
    """A plugin is unknown, cannot be imported, or does not follow its protocol."""


class SourceError(FieldsizeError):
    """An input (recording, folder, camera) is missing, unreadable, truncated or has no usable data."""


class NoCameraError(SourceError):
    """A live camera was asked for and none is connected."""


class SinkError(FieldsizeError):
    """An output (CSV, Rerun recording, manifest) could not be written."""
