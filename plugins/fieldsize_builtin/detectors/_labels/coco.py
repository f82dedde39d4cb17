"""COCO JSON: `images` (id, file_name, width, height), `annotations` (image_id, category_id, bbox
[x, y, w, h] in pixels, optional polygon `segmentation`, optional `score`) and `categories` (id, name).

Crowd annotations (iscrowd 1: a group of objects, not one) are skipped, and RLE masks are not read
(their box is used); both with a warning.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from fieldsize_builtin.detectors._labels.model import (
    ImageLabels,
    Label,
    confidence,
    image_stem,
    malformed,
    number,
    read_text,
)

log = logging.getLogger("fieldsize")


def read_coco(path: Path) -> dict[str, ImageLabels]:
    """Every image's labels, by file stem."""
    try:
        data = json.loads(read_text(path))
    except json.JSONDecodeError as exc:
        raise malformed(f"{path} line {exc.lineno}", f"not valid JSON ({exc.msg})") from None
    if isinstance(data, list):
        raise malformed(str(path), "a list of results names no image files: give a COCO file with 'images', "
                        "'annotations' and 'categories'")
    if not isinstance(data, dict) or not all(isinstance(data.get(k), list) for k in ("images", "annotations")):
        raise malformed(str(path), "expected a COCO object with 'images' and 'annotations' lists")
    names = _categories(data.get("categories") or [], path)
    images, stems = _images(data["images"], path)
    labels: dict[Any, list[Label]] = {image_id: [] for image_id in images}
    crowd = rle = 0
    for j, ann in enumerate(data["annotations"]):
        where = f"{path}, annotations[{j}]"
        if not isinstance(ann, dict):
            raise malformed(where, "an annotation must be an object")
        image_id = _field(ann, "image_id", where)
        if image_id not in images:
            raise malformed(where, f"image_id {image_id!r} is not in 'images'")
        if ann.get("iscrowd"):
            crowd += 1
            continue
        bbox = _field(ann, "bbox", where)
        if not isinstance(bbox, list) or len(bbox) != 4:
            raise malformed(where, f"bbox must be [x, y, w, h], got {bbox!r}")
        x, y, w, h = (number(v, where, "bbox") for v in bbox)
        category = _field(ann, "category_id", where)
        if names and category not in names:
            raise malformed(where, f"category_id {category!r} is not in 'categories'")
        segmentation = ann.get("segmentation")
        rle += isinstance(segmentation, dict)
        labels[image_id].append(Label(
            where,
            (x, y, x + w, y + h),
            _polygons(segmentation, where) if isinstance(segmentation, list) else (),
            class_id=_class_id(category, where),
            class_name=names.get(category),
            confidence=confidence(ann["score"], where) if "score" in ann else 1.0,
        ))
    if crowd:
        log.warning("warning: labels: %s: %d crowd annotations (iscrowd 1) skipped", path, crowd)
    if rle:
        log.warning("warning: labels: %s: %d RLE masks not read; their boxes are used", path, rle)
    return {stems[i]: ImageLabels(path, tuple(labels[i]), size=images[i]) for i in images}


def _field(obj: dict[str, Any], key: str, where: str) -> Any:
    if key not in obj:
        raise malformed(where, f"no {key!r}")
    return obj[key]


def _class_id(category: Any, where: str) -> int:
    if isinstance(category, bool) or not isinstance(category, int):
        raise malformed(where, f"category_id must be a whole number, got {category!r}")
    return category


def _categories(categories: list[Any], path: Path) -> dict[int, str]:
    names = {}
    for k, c in enumerate(categories):
        where = f"{path}, categories[{k}]"
        if not isinstance(c, dict):
            raise malformed(where, "a category must be an object with 'id' and 'name'")
        names[_class_id(_field(c, "id", where), where)] = str(_field(c, "name", where))
    return names


def _images(images: list[Any], path: Path) -> tuple[dict[Any, tuple[int, int] | None], dict[Any, str]]:
    """Image id -> (width, height) when given, and image id -> file stem."""
    sizes: dict[Any, tuple[int, int] | None] = {}
    stems: dict[Any, str] = {}
    seen: dict[str, str] = {}
    for k, im in enumerate(images):
        where = f"{path}, images[{k}]"
        if not isinstance(im, dict):
            raise malformed(where, "an image must be an object with 'id' and 'file_name'")
        image_id, file_name = _field(im, "id", where), str(_field(im, "file_name", where))
        if image_id in stems:
            raise malformed(where, f"image id {image_id!r} is given twice")
        stem = image_stem(file_name)
        if stem in seen:
            raise malformed(where, f"{file_name!r} and {seen[stem]!r} have the same stem: labels match frames by stem")
        seen[stem] = file_name
        w, h = im.get("width"), im.get("height")
        sizes[image_id] = (int(number(w, where, "width")), int(number(h, where, "height"))) if w and h else None
        stems[image_id] = stem
    return sizes, stems


def _polygons(segmentation: list[Any], where: str) -> tuple[np.ndarray, ...]:
    out = []
    for polygon in segmentation:
        if not isinstance(polygon, list) or len(polygon) < 6 or len(polygon) % 2:
            raise malformed(where, "a segmentation polygon must be a list [x1, y1, x2, y2, x3, y3, ...]")
        out.append(np.array([number(v, where, "segmentation") for v in polygon], np.float64).reshape(-1, 2))
    return tuple(out)
