"""fieldsize.tracks.Sighting is packed (a survey keeps every one until its final fruit table) yet reads
back every field exactly, as the frozen dataclass it was."""

from __future__ import annotations

import copy
import math
import pickle
import sys

import numpy as np
import pytest

from fieldsize.tracks import FIELDS, Sighting


def _full(world: bool = True) -> Sighting:
    return Sighting(frame=123456, class_name="tomato", confidence=0.912345678901, center_mm=(-12.3456789, 0.1, 612.75),
                    height_mm=61.23456789, width_mm=-0.0, mass_g=math.nan, depth_valid_fraction=1 / 3,
                    flags=(1 << 40) | 5, focal_px=385.123, xyxy=(1.5, 2.25, 600.125, 479.999),
                    outline_visible=0.123456789, world_mm=(1e-300, -2.5, 3e300) if world else None,
                    depth_rel_sigma=0.0123)


def test_every_field_reads_back_exactly():
    s = _full()
    assert (s.frame, s.class_name, s.flags) == (123456, "tomato", (1 << 40) | 5)
    assert s.confidence == 0.912345678901 and s.height_mm == 61.23456789 and s.depth_valid_fraction == 1 / 3
    assert math.copysign(1.0, s.width_mm) == -1.0 and math.isnan(s.mass_g)
    assert s.center_mm == (-12.3456789, 0.1, 612.75) and isinstance(s.center_mm, tuple)
    assert s.xyxy == (1.5, 2.25, 600.125, 479.999) and s.world_mm == (1e-300, -2.5, 3e300)
    assert (s.focal_px, s.outline_visible, s.depth_rel_sigma) == (385.123, 0.123456789, 0.0123)
    assert _full(world=False).world_mm is None
    assert list(s.fields()) == list(FIELDS)


def test_positional_arguments_defaults_and_numpy_numbers_as_before():
    s = Sighting(np.int64(4), "apple", np.float32(0.5), tuple(np.array([1.0, 2.0, 3.0])), 50.0, 60.0, math.nan, 1.0,
                 np.int64(2), 600.0)
    assert s.frame == 4 and type(s.frame) is int and s.confidence == 0.5 and s.center_mm == (1.0, 2.0, 3.0)
    assert all(math.isnan(v) for v in s.xyxy) and math.isnan(s.outline_visible) and s.world_mm is None
    assert math.isnan(s.depth_rel_sigma)


def test_frozen_compared_by_value_and_pickled_by_value():
    s = _full()
    with pytest.raises(AttributeError):
        s.frame = 1  # type: ignore[misc]
    assert s == _full() and hash(s) == hash(_full()) and s != _full(world=False)
    assert pickle.loads(pickle.dumps(s)) == s and copy.deepcopy(s) is s
    assert repr(s).startswith("Sighting(frame=123456, class_name='tomato', ")


def test_a_sighting_is_small():
    # A survey keeps every sighting until its final table: the frozen dataclass of floats and tuples it was
    # took about 650 bytes; issue 12's flat memory needs it far smaller.
    assert sys.getsizeof(_full(world=False)) <= 200
