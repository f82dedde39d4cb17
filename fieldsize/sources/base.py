"""The interface every source implements: a context manager that yields `Frame`s in order."""

from __future__ import annotations

from collections.abc import Iterator
from types import TracebackType
from typing import Any

from fieldsize.types import Frame


class Source:
    """Base class. Subclasses acquire resources in `open()`, release them in `close()`, yield in `frames()`;
    `with source:` calls the two.

    `info` describes the input for the manifest (kind, path, device, serial, stream intrinsics...).
    `timings_ms` accumulates time spent per internal stage (e.g. 'decode', 'align') for the benchmark.
    """

    kind = "source"

    def __init__(self) -> None:
        self.info: dict[str, Any] = {"kind": self.kind}
        self.timings_ms: dict[str, float] = {}

    def _add_time(self, stage: str, ms: float) -> None:
        self.timings_ms[stage] = self.timings_ms.get(stage, 0.0) + ms

    def frames(self) -> Iterator[Frame]:
        raise NotImplementedError

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()

    def open(self) -> None:
        """Acquire the input (a file, a device). Must be safe to call when already open."""

    def close(self) -> None:
        """Release the input. Must be safe to call more than once."""

    def __enter__(self) -> Source:
        self.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
