"""Giving every label both a class id and a class name, and keeping only the classes asked for.

A file gives an id (YOLO; COCO without categories: named from the class names, else class0, class1, ...),
a name (VOC, CSV: numbered in the order of the class names, then alphabetically), both (COCO), or
neither (a CSV without class_name: class 0).
"""

from __future__ import annotations

import difflib
from dataclasses import replace

from fieldsize.errors import ConfigError
from fieldsize_builtin.detectors._labels.model import ImageLabels, Label, malformed

ClassNames = tuple[list[str], str]  # the names in id order, and where they come from (an option or a file)


def name_classes(images: dict[str, ImageLabels], names: ClassNames | None) -> dict[str, ImageLabels]:
    given = names[0] if names is not None else []
    ids: dict[str, int] = {}
    for i, name in enumerate(given):
        ids.setdefault(name, i)
    named_only = {
        label.class_name for image in images.values() for label in image.labels
        if label.class_id is None and label.class_name is not None
    }
    for next_id, name in enumerate(sorted(named_only - set(ids)), start=len(given)):
        ids[name] = next_id

    def complete(label: Label) -> Label:
        if label.class_name is not None:
            return label if label.class_id is not None else replace(label, class_id=ids[label.class_name])
        class_id = label.class_id if label.class_id is not None else 0
        if names is None:
            return replace(label, class_id=class_id, class_name=f"class{class_id}")
        if class_id >= len(given):
            raise malformed(label.where, f"class id {class_id} has no name ({len(given)} class names in {names[1]})")
        return replace(label, class_id=class_id, class_name=given[class_id])

    return {stem: replace(image, labels=tuple(map(complete, image.labels))) for stem, image in images.items()}


def keep_classes(
    images: dict[str, ImageLabels], classes: list[str], names: ClassNames | None
) -> dict[str, ImageLabels]:
    """Only the labels of `classes`; a class neither in the class names nor in any label is an error."""
    known = set(names[0] if names is not None else []) | {
        label.class_name for image in images.values() for label in image.labels
    }
    for c in classes:
        if c not in known:
            close = difflib.get_close_matches(c, sorted(known), n=3)
            hint = f"did you mean {', '.join(map(repr, close))}?" if close else f"classes: {', '.join(sorted(known)[:20])}"
            raise ConfigError(f"detector.options.classes: no label has class {c!r} ({hint})")
    wanted = set(classes)
    return {
        stem: replace(image, labels=tuple(label for label in image.labels if label.class_name in wanted))
        for stem, image in images.items()
    }
