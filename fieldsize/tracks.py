"""What a tracker remembers of each fruit: one small Sighting per detection it assigned, per Track.

A sighting keeps only the numbers fusion needs (no images, masks or boxes), and a survey keeps every one
until its final fruit table, so a sighting is packed: its numbers are one immutable bytes object (about
180 bytes a sighting, against some 650 as a frozen dataclass of Python floats and tuples), read back
exactly (float64 and int64) as attributes. Its interface is that of the frozen dataclass it was.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fieldsize.types import Flag, FrameResult

UNRELIABLE_CENTRE = int(Flag.EDGE_CUT | Flag.SHAPE_REJECTED)

NAN4 = (math.nan, math.nan, math.nan, math.nan)
# frame, flags, class name (an index into _CLASS_NAMES), then SCALARS, the centre, the box; the world
# centre follows only when the survey has one.
SCALARS = ("confidence", "height_mm", "width_mm", "mass_g", "depth_valid_fraction", "focal_px", "outline_visible",
           "depth_rel_sigma")
_HEAD = struct.Struct("<qqH")
_RECORD = struct.Struct(f"<qqH{len(SCALARS)}d3d4d")
_WORLD = struct.Struct("<3d")
_CENTRE_AT = _HEAD.size + 8 * len(SCALARS)
_BOX_AT = _CENTRE_AT + 24
_CLASS_NAMES: list[str] = []  # the few class names of the surveys of this process
_CLASS_INDEX: dict[str, int] = {}
_DOUBLE = struct.Struct("<d").unpack_from
_INT = struct.Struct("<q").unpack_from
_INDEX = struct.Struct("<H").unpack_from
_TRIPLE = struct.Struct("<3d").unpack_from
_QUAD = struct.Struct("<4d").unpack_from


def _class_index(name: str) -> int:
    index = _CLASS_INDEX.get(name)
    if index is None:
        if len(_CLASS_NAMES) >= 1 << 16:
            raise ValueError("more than 65536 class names in one process")
        index = _CLASS_INDEX[name] = len(_CLASS_NAMES)
        _CLASS_NAMES.append(name)
    return index


def _scalar(offset: int, doc: str) -> property:
    return property(lambda self: _DOUBLE(self, offset)[0], doc=doc)


class Sighting(bytes):
    """One detection as a track keeps it (frozen; compared and hashed by value):

    frame; class_name; confidence; center_mm (x, y, z in the colour camera frame of that frame, NaN where
    not located); height_mm; width_mm; mass_g; depth_valid_fraction; flags (fieldsize.types.Flag bits of
    the detection, its depth sample and its measurement); focal_px (depth camera focal length, for the
    depth noise model); xyxy (the detection's box); outline_visible (share of the outline where the fruit
    really ends, NaN: not known); world_mm (centre in the world frame when the survey has a mount, else
    None); depth_rel_sigma (the sampler's own relative depth uncertainty, reference ranging; NaN: the
    stereo model)."""

    __slots__ = ()

    def __new__(
        cls,
        frame: int,
        class_name: str,
        confidence: float,
        center_mm: Sequence[float],
        height_mm: float,
        width_mm: float,
        mass_g: float,
        depth_valid_fraction: float,
        flags: int,
        focal_px: float,
        xyxy: Sequence[float] = NAN4,
        outline_visible: float = math.nan,
        world_mm: Sequence[float] | None = None,
        depth_rel_sigma: float = math.nan,
    ) -> Sighting:
        x, y, z = center_mm
        x1, y1, x2, y2 = xyxy
        packed = _RECORD.pack(int(frame), int(flags), _class_index(str(class_name)), confidence, height_mm, width_mm,
                              mass_g, depth_valid_fraction, focal_px, outline_visible, depth_rel_sigma, x, y, z,
                              x1, y1, x2, y2)
        if world_mm is not None:
            packed += _WORLD.pack(*world_mm)
        return super().__new__(cls, packed)

    frame = property(lambda self: _INT(self, 0)[0])
    flags = property(lambda self: _INT(self, 8)[0])
    class_name = property(lambda self: _CLASS_NAMES[_INDEX(self, 16)[0]])
    confidence = _scalar(_HEAD.size, "detector confidence")
    height_mm = _scalar(_HEAD.size + 8, "height, mm")
    width_mm = _scalar(_HEAD.size + 16, "width, mm")
    mass_g = _scalar(_HEAD.size + 24, "mass, g (NaN without a mass model)")
    depth_valid_fraction = _scalar(_HEAD.size + 32, "share of valid depth in the sample")
    focal_px = _scalar(_HEAD.size + 40, "depth camera focal length, px")
    outline_visible = _scalar(_HEAD.size + 48, "share of the outline seen (NaN: not known)")
    depth_rel_sigma = _scalar(_HEAD.size + 56, "the sampler's own relative depth sigma (NaN: stereo model)")

    @property
    def center_mm(self) -> tuple[float, float, float]:
        return _TRIPLE(self, _CENTRE_AT)  # type: ignore[return-value]

    @property
    def xyxy(self) -> tuple[float, float, float, float]:
        return _QUAD(self, _BOX_AT)  # type: ignore[return-value]

    @property
    def world_mm(self) -> tuple[float, float, float] | None:
        return _TRIPLE(self, _RECORD.size) if len(self) > _RECORD.size else None  # type: ignore[return-value]

    def fields(self) -> dict[str, Any]:
        """Every field by name, in the constructor's order."""
        return {name: getattr(self, name) for name in FIELDS}

    def __repr__(self) -> str:
        return "Sighting(" + ", ".join(f"{k}={v!r}" for k, v in self.fields().items()) + ")"

    __str__ = __repr__

    def __reduce__(self) -> tuple[Any, ...]:
        return Sighting, tuple(self.fields().values())  # by value: class-name indices are this process's

    def __copy__(self) -> Sighting:
        return self

    def __deepcopy__(self, memo: dict[int, Any]) -> Sighting:
        return self


FIELDS = ("frame", "class_name", "confidence", "center_mm", "height_mm", "width_mm", "mass_g", "depth_valid_fraction",
          "flags", "focal_px", "xyxy", "outline_visible", "world_mm", "depth_rel_sigma")


@dataclass
class Track:
    track_id: int
    sightings: list[Sighting] = field(default_factory=list)
    merged_ids: tuple[int, ...] = ()  # ids of fragments joined into this track (their detections carry them)

    @property
    def first_frame(self) -> int:
        return self.sightings[0].frame

    @property
    def last_frame(self) -> int:
        return self.sightings[-1].frame


def sightings(result: FrameResult) -> list[Sighting]:
    """One Sighting per detection of a frame, row for row."""
    frame, det, samples, meas = result.frame, result.detections, result.samples, result.measurements
    focal = (frame.depth_intrinsics or frame.intrinsics).fx
    flags = result.flags
    mass = meas.mass_g if meas.mass_g is not None else np.full(len(result), np.nan)
    visible = samples.outline_visible if samples.outline_visible is not None else np.full(len(result), np.nan)
    world = meas.world_mm
    if samples.depth_sigma_mm is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            rel_sigma = samples.depth_sigma_mm / samples.depth_mm
    else:
        rel_sigma = np.full(len(result), np.nan)
    return [
        Sighting(
            frame=frame.index,
            class_name=str(det.class_name[i]),
            confidence=float(det.confidence[i]),
            center_mm=(float(meas.center_mm[i, 0]), float(meas.center_mm[i, 1]), float(meas.center_mm[i, 2])),
            height_mm=float(meas.height_mm[i]),
            width_mm=float(meas.width_mm[i]),
            mass_g=float(mass[i]),
            depth_valid_fraction=float(samples.valid_fraction[i]),
            flags=int(flags[i]),
            focal_px=float(focal),
            xyxy=tuple(float(v) for v in det.xyxy[i]),  # type: ignore[arg-type]
            outline_visible=float(visible[i]),
            world_mm=None if world is None else (float(world[i, 0]), float(world[i, 1]), float(world[i, 2])),
            depth_rel_sigma=float(rel_sigma[i]),
        )
        for i in range(len(result))
    ]
