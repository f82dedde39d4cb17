"""Detections read from annotation files: hand-labelled fruit, or another tool's detections.

Formats (readers in `_labels/`): YOLO .txt (boxes or segmentation polygons, normalised), COCO JSON,
Pascal VOC XML and a CSV of pixel boxes. Every file is read when the detector starts, so a malformed one
fails the profile before a survey does. A frame gets the labels of its name (the image file's stem) or,
without a name (a recording), of its index (`000012.txt` or `12.txt` for frame 12).

Polygons become masks (a pixel is in when its centre is inside); in a frame where some labels have a
polygon and others only a box, those get their box filled. Boxes are clipped to the image; one that is
degenerate, lies outside the image, or whose polygon covers no pixel is skipped with a warning.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field, field_validator
from pydantic_core import PydanticCustomError

from fieldsize.errors import SourceError
from fieldsize.protocols import PluginConfig
from fieldsize.types import Detections, Flag, Frame
from fieldsize_builtin.detectors._labels.classes import ClassNames, keep_classes, name_classes
from fieldsize_builtin.detectors._labels.index import LabelIndex, read_all, resolve_format
from fieldsize_builtin.detectors._labels.model import Label
from fieldsize_builtin.detectors._labels.raster import box_mask, union_mask
from fieldsize_builtin.detectors._labels.yolo import find_class_names

log = logging.getLogger("fieldsize")


def _frame_text(frame: Frame) -> str:
    return f"'{frame.name}'" if frame.name is not None else f"index {frame.index}"


class LabelsDetector:
    """Boxes, masks and classes from annotation files, matched to frames by file stem (or frame index)."""

    class Config(PluginConfig):
        path: Path = Field(
            description="A folder of label files (YOLO .txt or VOC .xml, one per image; a COCO .json or a .csv "
            "alone in it) or one file; in a profile a relative path is taken from the profile's folder, ~ and "
            "$VARIABLES are expanded."
        )
        format: Literal["auto", "yolo", "coco", "voc", "csv"] = Field(
            "auto", description="The labels' format; auto tells it from the files' suffixes."
        )
        class_names: list[str] | None = Field(
            None,
            min_length=1,
            description="Class names in id order: they name YOLO's class ids (default: a classes.txt or data.yaml "
            "in the labels folder or up to two above it, else class0, class1, ...) and give VOC and CSV names "
            "their ids (other names follow alphabetically).",
        )
        classes: list[str] = Field(
            default_factory=list, description="Keep only labels of these class names (empty: all)."
        )
        missing: Literal["empty", "error"] = Field(
            "empty",
            description="A frame without labels: no detections (empty), or stop the survey (error). An empty "
            "YOLO file, a VOC file without objects, a COCO image without annotations are labels: no fruit.",
        )
        edge_margin_px: float = Field(
            1.0, ge=0.0, le=100.0, description="Flag edge_cut when a box comes within this many pixels of the border."
        )

        @field_validator("path")
        @classmethod
        def _exists(cls, value: Path) -> Path:
            path = Path(os.path.abspath(Path(value).expanduser()))  # from the current folder, '..' folded
            if not path.exists():
                raise PydanticCustomError("path_not_found", "labels not found: {path}", {"path": str(path)})
            return path

    def __init__(self, config: Config) -> None:
        self.config = config
        self.format = resolve_format(config.path, config.format)
        images = read_all(config.path, self.format)
        names = self._class_names()
        images = name_classes(images, names)
        if config.classes:
            images = keep_classes(images, config.classes, names)
        self._index = LabelIndex(images)
        self._warned_missing = False

    def _class_names(self) -> ClassNames | None:
        """The names of class ids and where they come from, if anywhere."""
        if self.config.class_names is not None:
            return list(self.config.class_names), "class_names"
        if self.format != "yolo":
            return None
        folder = self.config.path if self.config.path.is_dir() else self.config.path.parent
        found = find_class_names(folder)
        return None if found is None else (found[0], str(found[1]))

    def detect(self, frame: Frame) -> Detections:
        image = self._index.find(frame)
        if image is None:
            return self._missing(frame)
        h, w = frame.shape
        if image.size is not None and image.size != (w, h):
            raise SourceError(
                f"labels for frame {_frame_text(frame)} in {image.source} are for a {image.size[0]}x{image.size[1]} "
                f"image; the frame is {w}x{h}"
            )
        scale = np.array([w, h, w, h], np.float64) if image.normalised else np.ones(4)
        kept: list[tuple[Label, np.ndarray, np.ndarray | None]] = []
        for label in image.labels:
            box = np.array(label.xyxy, np.float64) * scale
            clipped = np.clip(box, 0.0, [w, h, w, h])
            problem = None
            if not (box[2] > box[0] and box[3] > box[1]):
                problem = "is degenerate"
            elif not (clipped[2] > clipped[0] and clipped[3] > clipped[1]):
                problem = f"lies outside the {w}x{h} image"
            mask = None
            if problem is None and label.polygons:
                mask = union_mask(tuple(p * scale[:2] for p in label.polygons), (h, w))
                if not mask.any():
                    problem = "has a polygon that covers no pixel"
            if problem is not None:
                log.warning("warning: labels: %s: box [%s] %s; skipped", label.where,
                            ", ".join(f"{v:.1f}" for v in box), problem)
                continue
            kept.append((label, clipped, mask))
        return self._detections(kept, (h, w))

    def _missing(self, frame: Frame) -> Detections:
        where = f"no labels for frame {_frame_text(frame)} in {self.config.path}"
        if self.config.missing == "error":
            raise SourceError(f"{where} (missing: error)")
        if not self._warned_missing:
            self._warned_missing = True
            log.warning("warning: labels: %s; frames without labels get no detections", where)
        return Detections.empty()

    def _detections(self, kept: list[tuple[Label, np.ndarray, np.ndarray | None]], shape: tuple[int, int]) -> Detections:
        if not kept:
            return Detections.empty()
        h, w = shape
        xyxy = np.array([box for _, box, _ in kept])
        masks = None
        if any(mask is not None for _, _, mask in kept):
            masks = np.stack([mask if mask is not None else box_mask(box, shape) for _, box, mask in kept])
        m = self.config.edge_margin_px
        edge = (xyxy[:, 0] <= m) | (xyxy[:, 1] <= m) | (xyxy[:, 2] >= w - m) | (xyxy[:, 3] >= h - m)
        return Detections(
            xyxy=xyxy,
            confidence=np.array([label.confidence for label, _, _ in kept]),
            class_id=np.array([label.class_id for label, _, _ in kept], np.int64),
            class_name=np.array([label.class_name for label, _, _ in kept], dtype=object),
            mask=masks,
            flags=np.where(edge, int(Flag.EDGE_CUT), 0).astype(np.int64),
        )

