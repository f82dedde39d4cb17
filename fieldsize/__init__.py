"""fieldsize: measure fruit position and size with depth cameras."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("fieldsize")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"
