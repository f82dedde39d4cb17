"""Pascal VOC XML: one file per image, `<annotation>` with `<size>` and an `<object>` per object
(`<name>`, `<bndbox>` xmin ymin xmax ymax).

VOC's coordinates are 1-based pixel indices, both ends included (xmin 1 to xmax W is the whole width),
as the VOC devkit and detectron2 read them: the box in pixel edges is [xmin - 1, xmax].
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from fieldsize_builtin.detectors._labels.model import ImageLabels, Label, malformed, number


def read_voc_file(path: Path) -> ImageLabels:
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        line, _ = exc.position
        raise malformed(f"{path} line {line}", "not valid XML") from None
    except OSError as exc:
        raise malformed(str(path), f"cannot read it ({exc.strerror})") from None
    if root.tag != "annotation":
        raise malformed(str(path), f"expected a Pascal VOC <annotation>, got <{root.tag}>")
    labels = []
    for k, obj in enumerate(root.findall("object"), start=1):
        where = f"{path}, object {k}"
        name = (obj.findtext("name") or "").strip()
        if not name:
            raise malformed(where, "no <name>")
        box = obj.find("bndbox")
        if box is None:
            raise malformed(where, "no <bndbox>")
        x1, y1, x2, y2 = (number(box.findtext(tag), where, f"<{tag}>") for tag in ("xmin", "ymin", "xmax", "ymax"))
        labels.append(Label(where, (x1 - 1.0, y1 - 1.0, x2, y2), class_name=name))
    return ImageLabels(path, tuple(labels), size=_size(root, path))


def _size(root: ET.Element, path: Path) -> tuple[int, int] | None:
    """(width, height) from <size>; None where it is missing or 0 (some tools write 0 for unknown)."""
    size = root.find("size")
    if size is None or size.findtext("width") is None or size.findtext("height") is None:
        return None
    w, h = (int(number(size.findtext(tag), f"{path}, <size>", f"<{tag}>")) for tag in ("width", "height"))
    return (w, h) if w > 0 and h > 0 else None
