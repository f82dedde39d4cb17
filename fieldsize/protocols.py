"""What a plugin must provide. Each plugin class carries its own pydantic `Config` model.

A plugin is constructed with a validated config instance and is then called once per frame. Plugins
must not keep per-frame state that changes results (trackers, later, are the exception).
"""

from __future__ import annotations

from typing import ClassVar, Protocol, runtime_checkable

from pydantic import BaseModel, ConfigDict

from fieldsize.types import DepthSamples, Detections, Frame, Measurements


class PluginConfig(BaseModel):
    """Base for plugin option models: unknown options are errors, values are checked on assignment."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=True)


@runtime_checkable
class Detector(Protocol):
    Config: ClassVar[type[BaseModel]]

    def __init__(self, config: BaseModel) -> None: ...

    def detect(self, frame: Frame) -> Detections: ...


@runtime_checkable
class Sampler(Protocol):
    Config: ClassVar[type[BaseModel]]

    def __init__(self, config: BaseModel) -> None: ...

    def sample(self, frame: Frame, detections: Detections) -> DepthSamples: ...


@runtime_checkable
class Sizer(Protocol):
    Config: ClassVar[type[BaseModel]]

    def __init__(self, config: BaseModel) -> None: ...

    def size(self, frame: Frame, detections: Detections, samples: DepthSamples) -> Measurements: ...


# entry-point group suffix -> (protocol, the method every plugin of that kind must have)
KINDS: dict[str, tuple[type, str]] = {
    "detectors": (Detector, "detect"),
    "samplers": (Sampler, "sample"),
    "sizers": (Sizer, "size"),
}
