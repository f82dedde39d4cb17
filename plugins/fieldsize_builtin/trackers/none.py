"""`none`: every detection is its own track (a fruit per detection); for tests and comparisons."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from pydantic import Field

from fieldsize.protocols import PluginConfig
from fieldsize.tracks import Track, sightings
from fieldsize.types import FrameResult

if TYPE_CHECKING:
    from fieldsize.camera_motion import CameraPath


class NoTracking:
    class Config(PluginConfig):
        keep: bool = Field(True, description="Report every detection as a one-sighting fruit in fruits.csv.")

    def __init__(self, config: Config) -> None:
        self.config = config
        self._tracks: list[Track] = []

    def update(self, result: FrameResult) -> np.ndarray:
        first = len(self._tracks)
        if self.config.keep:
            self._tracks.extend(Track(first + i, [s]) for i, s in enumerate(sightings(result)))
        return np.arange(first, first + len(result), dtype=np.int64) if self.config.keep else np.full(len(result), -1)

    def tracks(self) -> list[Track]:
        return list(self._tracks)

    def finish(self) -> list[Track]:
        return list(self._tracks)

    def join(self, tracks: list[Track], path: CameraPath) -> list[Track]:
        return tracks
