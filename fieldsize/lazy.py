"""Packages whose names are imported on first use, so that importing the package stays cheap."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from importlib import import_module
from typing import Any


def lazy_names(package: str, homes: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """`__getattr__` and `__dir__` for `package`: each name in `homes` is loaded from its module (a full
    dotted name) when first asked for, then kept in the package."""
    namespace = import_module(package).__dict__

    def __getattr__(name: str) -> Any:
        if name not in homes:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(import_module(homes[name]), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(homes))

    return __getattr__, __dir__


def lazy_module(name: str, namespace: dict[str, Any], alias: str) -> Any:
    """A stand-in for `import name as alias` in the module whose globals are `namespace`: the first
    attribute asked of it imports `name` and puts the module itself under `alias`, so later uses cost
    nothing. For modules that must load without numpy or OpenCV (a CLI answering a missing input); a type
    checker should see the real import (under TYPE_CHECKING)."""

    class Pending:
        def __getattr__(self, attribute: str) -> Any:
            module = import_module(name)
            namespace[alias] = module
            return getattr(module, attribute)

        def __repr__(self) -> str:
            return f"<{name}, imported on first use>"

    return Pending()
