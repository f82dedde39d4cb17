"""The interface every source implements: a context manager that yields `Frame`s in order; and what a
source class declares to be installable as a plugin (`SourcePlugin`)."""

from __future__ import annotations

from collections.abc import Iterator
from types import TracebackType
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

from pydantic import BaseModel, ConfigDict

if TYPE_CHECKING:
    from fieldsize.types import Frame


class SourceOptions(BaseModel):
    """A source's options, as `open_source(spec, **options)` passes them. Sources without options use this
    one as it is; unknown options are errors."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class Source:
    """Base class. Subclasses acquire resources in `open()`, release them in `close()`, yield in `frames()`;
    `with source:` calls the two.

    `info` describes the input for the manifest (kind, path, device, serial, stream intrinsics...).
    `timings_ms` accumulates time spent per internal stage (e.g. 'decode', 'align') for the benchmark.
    `has_depth` is False for an input of colour images alone (its frames carry all-zero depth): the survey
    then needs a sampler that declares `needs_depth = False`.
    """

    kind = "source"
    Config: ClassVar[type[BaseModel]] = SourceOptions
    has_depth: bool = True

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


@runtime_checkable
class SourcePlugin(Protocol):
    """A source class registered in the entry-point group `fieldsize.sources`.

    `open_source(spec)` asks each installed source whether it `accepts(spec)` (a cheap look at the text
    or the path: no file is opened) and builds the first that does with `from_spec`. `accepts_description`
    says what it accepts, for the error listing what the installed sources take; `replayable` says whether
    its input can be played again (a recording can, a live camera cannot).
    """

    Config: ClassVar[type[BaseModel]]
    accepts_description: ClassVar[str]
    replayable: ClassVar[bool]

    @classmethod
    def accepts(cls, spec: str) -> bool: ...

    @classmethod
    def from_spec(cls, spec: str, config: BaseModel) -> Source: ...
