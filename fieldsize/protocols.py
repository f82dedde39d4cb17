"""The seams between stages: what a plugin must provide, and what a sink must do.

Each plugin class carries its own pydantic `Config` model. A plugin is constructed with a validated
config instance and is then called once per frame. Plugins must not keep per-frame state that changes
results, except trackers, whose job that is.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar, Protocol, runtime_checkable

from pydantic import BaseModel, ConfigDict

from fieldsize.sources.base import SourcePlugin

if TYPE_CHECKING:
    import numpy as np

    from fieldsize.camera_motion import CameraPath
    from fieldsize.survey_end import SurveyEnd
    from fieldsize.tracks import Track
    from fieldsize.types import DepthSamples, Detections, Frame, FrameResult, Measurements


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
    """Where each detection is in depth. A sampler that never reads the depth image declares
    `needs_depth = False` (a class attribute; an instance may set its own from its options); one that does
    not declare it needs depth, and the survey refuses an input without depth (colour images alone) for it."""

    Config: ClassVar[type[BaseModel]]

    def __init__(self, config: BaseModel) -> None: ...

    def sample(self, frame: Frame, detections: Detections) -> DepthSamples: ...


@runtime_checkable
class Sizer(Protocol):
    Config: ClassVar[type[BaseModel]]

    def __init__(self, config: BaseModel) -> None: ...

    def size(self, frame: Frame, detections: Detections, samples: DepthSamples) -> Measurements: ...


@runtime_checkable
class Tracker(Protocol):
    """Follows fruit from frame to frame. Called once per frame, in order, then `finish` once.

    `update` returns each detection's track id (-1 for none); ids are never reused. `tracks` gives the
    tracks worth reporting so far (for a table made during the survey), `finish` ends every track and
    gives them all, each with its sightings in frame order. `join` gets tracks from either and the
    camera path the fruit stage estimated from them, and returns them with the fragments of one fruit
    joined (a track's `merged_ids` naming the fragments it took in); a tracker that joins nothing
    returns them as they are.
    """

    Config: ClassVar[type[BaseModel]]

    def __init__(self, config: BaseModel) -> None: ...

    def update(self, result: FrameResult) -> np.ndarray: ...

    def tracks(self) -> list[Track]: ...

    def finish(self) -> list[Track]: ...

    def join(self, tracks: list[Track], path: CameraPath) -> list[Track]: ...


@runtime_checkable
class Sink(Protocol):
    """Writes what the survey measured; computes nothing itself.

    `write` gets every frame's result in order, as soon as it is measured; a result whose `fruits` is set
    also carries the fruit table made after that frame. `finish` gets the survey's end once, however the
    survey ended (complete, interrupted, failed), with the final fruit table when the survey tracks fruit.
    """

    def write(self, result: FrameResult) -> None: ...

    def finish(self, end: SurveyEnd) -> None: ...


# entry-point group suffix -> (protocol, the method every plugin of that kind must have)
KINDS: dict[str, tuple[type, str]] = {
    "detectors": (Detector, "detect"),
    "samplers": (Sampler, "sample"),
    "sizers": (Sizer, "size"),
    "trackers": (Tracker, "update"),
    "sources": (SourcePlugin, "accepts"),
}
