"""YOLO labels: one .txt per image, a line per object, coordinates normalised to the image size.

A line is `class cx cy w h` (a box) or `class x1 y1 x2 y2 x3 y3 ...` (a polygon of at least three
points, Ultralytics' segmentation format); either may end with a confidence (Ultralytics' save_conf).
Class names come from a `classes.txt` (a name per line, or `id name` lines) or a `data.yaml` (`names:`,
a list or an id: name mapping) in the labels folder or up to two folders above it.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from fieldsize_builtin.detectors._labels.model import (
    ImageLabels,
    Label,
    confidence,
    malformed,
    number,
    polygon_bounds,
    read_text,
)
from fieldsize.yaml_load import YamlProblem, loads

NAMES_FILES = ("classes.txt", "data.yaml")
_ID_AND_NAME = re.compile(r"^(\d+)\s+(\S.*)$")


def read_yolo_file(path: Path) -> ImageLabels:
    labels = []
    for n, line in enumerate(read_text(path).splitlines(), start=1):
        tokens = line.split()
        if tokens:
            labels.append(_label(tokens, f"{path} line {n}"))
    return ImageLabels(path, tuple(labels), normalised=True)


def _label(tokens: list[str], where: str) -> Label:
    class_id = number(tokens[0], where, "the class id")
    if class_id < 0 or class_id != int(class_id):
        raise malformed(where, f"the class id must be a whole number >= 0, got {tokens[0]!r}")
    values = [number(t, where, f"value {i}") for i, t in enumerate(tokens[1:], start=2)]
    score = 1.0
    if len(values) == 5 or (len(values) >= 7 and len(values) % 2):
        score = confidence(values.pop(), where)  # save_conf writes the score last
    if len(values) == 4:
        cx, cy, w, h = values
        return Label(where, (cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2), class_id=int(class_id), confidence=score)
    if len(values) >= 6:
        points = np.array(values, np.float64).reshape(-1, 2)
        return Label(where, polygon_bounds(points), (points,), class_id=int(class_id), confidence=score)
    raise malformed(
        where, f"expected 'class cx cy w h' or 'class x1 y1 x2 y2 x3 y3 ...', got {len(tokens)} values"
    )


def find_class_names(folder: Path) -> tuple[list[str], Path] | None:
    """The class names of the nearest names file in `folder` or up to two folders above it, and that file."""
    for parent in dict.fromkeys([folder, folder.parent, folder.parent.parent]):
        for name in NAMES_FILES:
            path = parent / name
            if path.is_file():
                return (read_classes_txt(path) if path.suffix == ".txt" else read_data_yaml(path)), path
    return None


def read_classes_txt(path: Path) -> list[str]:
    lines = [line.strip() for line in read_text(path).splitlines() if line.strip()]
    if not lines:
        raise malformed(str(path), "holds no class names")
    pairs = [_ID_AND_NAME.match(line) for line in lines]
    if not all(pairs):
        return lines
    by_id = {int(m.group(1)): m.group(2).strip() for m in pairs if m}
    if len(by_id) != len(lines):
        raise malformed(str(path), "a class id is given twice")
    return _in_id_order(by_id, path)


def read_data_yaml(path: Path) -> list[str]:
    try:
        data = loads(read_text(path))
    except YamlProblem as exc:
        raise malformed(f"{path} line {exc.line}" if exc.line else str(path), f"not valid YAML ({exc})") from None
    names = data.get("names") if isinstance(data, dict) else None
    if isinstance(names, list) and names:
        return [str(n) for n in names]
    if isinstance(names, dict) and names and all(isinstance(k, int) for k in names):
        return _in_id_order({k: str(v) for k, v in names.items()}, path)
    raise malformed(str(path), "expected 'names:' with a list of class names or an id: name mapping")


def _in_id_order(by_id: dict[int, str], path: Path) -> list[str]:
    if sorted(by_id) != list(range(len(by_id))):
        raise malformed(str(path), f"class ids must run from 0 to {len(by_id) - 1}, got {sorted(by_id)}")
    return [by_id[i] for i in range(len(by_id))]
