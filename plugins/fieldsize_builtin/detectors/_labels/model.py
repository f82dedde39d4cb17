"""What the label readers give, and the few helpers they share."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import numpy as np

from fieldsize.errors import ConfigError

WHERE = "detector.options.path"
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


@dataclass(frozen=True)
class Label:
    """One labelled object. Coordinates are pixel edges (the image spans [0, W] x [0, H]) or, for an
    image whose labels are `normalised`, fractions of the width and height."""

    where: str  # "FILE line N" or "FILE, object N": where warnings and errors point
    xyxy: tuple[float, float, float, float]
    polygons: tuple[np.ndarray, ...] = ()  # each (K, 2) x, y; the object is their union
    class_id: int | None = None  # None: the file names the class only
    class_name: str | None = None  # None: the file gives an id only
    confidence: float = 1.0


@dataclass(frozen=True)
class ImageLabels:
    """The labels of one image (none: labelled, and nothing on it)."""

    source: Path
    labels: tuple[Label, ...]
    normalised: bool = False
    size: tuple[int, int] | None = None  # (width, height) of the image they were made on, when the file says


def malformed(where: str, problem: str) -> ConfigError:
    return ConfigError(f"{WHERE}: {where}: {problem}")


def read_text(path: Path, encoding: str = "utf-8") -> str:
    try:
        return path.read_text(encoding=encoding)
    except OSError as exc:
        raise malformed(str(path), f"cannot read it ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise malformed(str(path), "not a UTF-8 text file") from None


def number(value: object, where: str, what: str) -> float:
    """A finite number from a file's text or JSON value, else a malformed-file error naming `what`."""
    if isinstance(value, bool):
        raise malformed(where, f"{what} must be a number, got {value!r}")
    try:
        out = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise malformed(where, f"{what} must be a number, got {value!r}") from None
    if not math.isfinite(out):
        raise malformed(where, f"{what} must be a finite number, got {value!r}")
    return out


def confidence(value: object, where: str) -> float:
    out = number(value, where, "the confidence")
    if not 0.0 <= out <= 1.0:
        raise malformed(where, f"the confidence must be in 0..1, got {out:g}")
    return out


def image_stem(file_name: str) -> str:
    """The stem labels are matched by: the name without its folders and without an image extension."""
    name = PurePosixPath(file_name.replace("\\", "/")).name
    path = PurePosixPath(name)
    return path.stem if path.suffix.lower() in IMAGE_SUFFIXES else name


def polygon_bounds(points: np.ndarray) -> tuple[float, float, float, float]:
    x1, y1 = points.min(axis=0)
    x2, y2 = points.max(axis=0)
    return float(x1), float(y1), float(x2), float(y2)
