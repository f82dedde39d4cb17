"""The sightings that place the camera path (camera_motion.reliable_centres): located, not cut, not rejected."""

from __future__ import annotations

import math

import numpy as np

from fieldsize.camera_motion import reliable_centres
from fieldsize.tracks import Sighting, Track
from fieldsize.types import Flag


def seen(frame: int, centre: tuple[float, float, float], flags: int = 0) -> Sighting:
    return Sighting(frame, "tomato", 0.9, centre, 60.0, 60.0, math.nan, 1.0, flags, 600.0)


def test_only_located_sightings_with_a_trusted_centre_place_the_path():
    track = Track(0, [
        seen(0, (1.0, 2.0, 600.0)),
        seen(1, (1.0, 2.0, 600.0), int(Flag.EDGE_CUT)),
        seen(2, (1.0, 2.0, 600.0), int(Flag.SHAPE_REJECTED)),
        seen(3, (math.nan, 2.0, 600.0)),
        seen(4, (1.0, 2.0, math.inf)),
        seen(5, (3.0, 4.0, 610.0), int(Flag.OCCLUDED)),  # occluded: its centre is still trusted
    ])
    frames, centres = reliable_centres(track)
    assert frames.dtype == np.int64 and frames.tolist() == [0, 5]
    assert centres.tolist() == [[1.0, 2.0, 600.0], [3.0, 4.0, 610.0]]
    frames, centres = reliable_centres(Track(1, [seen(0, (1.0, 2.0, 600.0), int(Flag.EDGE_CUT))]))
    assert frames.shape == (0,) and centres.shape == (0, 3)
