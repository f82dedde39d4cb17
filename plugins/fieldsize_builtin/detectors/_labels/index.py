"""Finding the label files, telling their format, and looking up a frame's labels.

A frame with a name (the folder source gives the colour image's stem) gets the labels of that stem; a
frame without one (a recording) those whose stem is its index as a number (`12`, `000012`).
"""

from __future__ import annotations

from pathlib import Path

from fieldsize.errors import ConfigError
from fieldsize.types import Frame
from fieldsize_builtin.detectors._labels.coco import read_coco
from fieldsize_builtin.detectors._labels.model import WHERE, ImageLabels
from fieldsize_builtin.detectors._labels.table import read_csv
from fieldsize_builtin.detectors._labels.voc import read_voc_file
from fieldsize_builtin.detectors._labels.yolo import NAMES_FILES, read_yolo_file

SUFFIXES = {"yolo": ".txt", "voc": ".xml", "coco": ".json", "csv": ".csv"}
PER_IMAGE = ("yolo", "voc")  # a file per image, in a folder; the others hold every image in one file


def _files(folder: Path, suffix: str) -> list[Path]:
    return sorted(
        p for p in folder.iterdir()
        if p.suffix.lower() == suffix and p.name.lower() not in NAMES_FILES and p.is_file()
    )


def resolve_format(path: Path, fmt: str) -> str:
    """The format of a labels file or folder: `fmt` unless it is `auto`."""
    if fmt != "auto":
        return fmt
    if path.is_file():
        found = [f for f, suffix in SUFFIXES.items() if path.suffix.lower() == suffix]
        if not found:
            raise ConfigError(f"{WHERE}: cannot tell the format of {path} from its suffix: set format")
        return found[0]
    present = {f for f, suffix in SUFFIXES.items() if _files(path, suffix)}
    if {"yolo", "voc"} <= present:
        raise ConfigError(f"{WHERE}: {path} holds both YOLO .txt and VOC .xml files: set format")
    for f in PER_IMAGE:
        if f in present:
            return f
    if {"coco", "csv"} <= present:
        raise ConfigError(f"{WHERE}: {path} holds both .json and .csv files: set format, or give the file as path")
    if not present:
        raise ConfigError(f"{WHERE}: no label files in {path} (YOLO .txt, VOC .xml, a COCO .json or a .csv)")
    return present.pop()


def _single_file(path: Path, fmt: str) -> Path:
    if path.is_file():
        return path
    files = _files(path, SUFFIXES[fmt])
    if len(files) != 1:
        what = "no" if not files else f"{len(files)}"
        raise ConfigError(f"{WHERE}: {what} {SUFFIXES[fmt]} files in {path}: give the {fmt} file itself as path")
    return files[0]


def read_all(path: Path, fmt: str) -> dict[str, ImageLabels]:
    """Every labelled image's labels, by stem, read from `path` in format `fmt` (not auto)."""
    if fmt == "coco":
        return read_coco(_single_file(path, fmt))
    if fmt == "csv":
        return read_csv(_single_file(path, fmt))
    read = read_yolo_file if fmt == "yolo" else read_voc_file
    files = [path] if path.is_file() else _files(path, SUFFIXES[fmt])
    if not files:
        raise ConfigError(f"{WHERE}: no {SUFFIXES[fmt]} files in {path}")
    out: dict[str, ImageLabels] = {}
    for f in files:
        if f.stem in out:
            raise ConfigError(f"{WHERE}: two label files for '{f.stem}': {out[f.stem].source.name} and {f.name}")
        out[f.stem] = read(f)
    return out


class LabelIndex:
    """The labels of each image, found by a frame's name or, for a frame without one, its index."""

    def __init__(self, images: dict[str, ImageLabels]) -> None:
        self.by_name = images
        self.by_index: dict[int, ImageLabels] = {}
        stems: dict[int, str] = {}
        for stem, labels in images.items():
            if stem.isascii() and stem.isdigit():  # isdigit() alone also takes other scripts' digits
                index = int(stem)
                if index in stems:
                    raise ConfigError(f"{WHERE}: '{stems[index]}' and '{stem}' both label frame {index}")
                stems[index] = stem
                self.by_index[index] = labels

    def find(self, frame: Frame) -> ImageLabels | None:
        if frame.name is not None:
            return self.by_name.get(frame.name)
        return self.by_index.get(frame.index)
