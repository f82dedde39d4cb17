"""What an export does not take on trust from the files it reads: a last row cut short (a survey or an
editor stopped while writing it) and sizes no fruit can have. Both are left out with one warning line,
so everything else in the file is still exported.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

from fieldsize.errors import SourceError

if TYPE_CHECKING:
    from fieldsize.export.runs import FruitRecord

T = TypeVar("T")

MAX_FRUIT_MM = 2000.0  # a jackfruit is under a metre; anything above this is a broken number, not a fruit


@contextmanager
def _without_cut_row(path: Path) -> Iterator[tuple[Path, int | None]]:
    """(the file to read, the cut line's number or None): every CSV row fieldsize writes ends in a newline,
    so a file that does not end in one was cut in its last row; a copy without that row is read instead."""
    try:
        data = path.read_bytes()
    except OSError:
        yield path, None  # the reader reports it
        return
    if not data or data.endswith(b"\n") or b"\n" not in data:
        yield path, None  # complete, or not even a full header (the reader reports that)
        return
    kept = data[: data.rindex(b"\n") + 1]
    with tempfile.TemporaryDirectory(prefix="fieldsize-export-") as folder:  # private to this user, removed
        copy = Path(folder) / path.name
        copy.write_bytes(kept)
        yield copy, kept.count(b"\n") + 1


def read_complete_rows(path: Path, read: Callable[[Path], T], warnings: list[str]) -> T:
    """`read(path)`, leaving out a last row cut short (with a line in `warnings`)."""
    with _without_cut_row(path) as (readable, cut_line):
        try:
            rows = read(readable)
        except SourceError as exc:
            raise SourceError(str(exc).replace(str(readable), str(path))) from None
    if cut_line is not None:
        warnings.append(f"{path}: its last row (line {cut_line}) is cut short, as by a stop while writing: left out")
    return rows


def _impossible(value: float, upper: float) -> bool:
    """Not a size a fruit can have: zero or negative, infinite, or over `upper` (NaN is 'not measured')."""
    return not math.isnan(value) and not 0.0 < value <= upper


def unsize_impossible(fruits: list[FruitRecord], path: Path, warnings: list[str]) -> list[FruitRecord]:
    """`fruits` with every sized fruit whose height, width, interval or mass is impossible counted but not
    sized, and one line in `warnings` giving how many."""
    out, bad = [], 0
    for f in fruits:
        sizes = (f.height_mm, f.width_mm)
        broken = f.sized and (
            any(_impossible(v, MAX_FRUIT_MM) for v in sizes)
            or any(not math.isnan(v) and not 0.0 <= v < math.inf for v in (f.height_ci95_mm, f.width_ci95_mm))
            or not math.isnan(f.mass_g) and not 0.0 <= f.mass_g < math.inf
        )
        if broken:
            bad += 1
            f = replace(f, sized=False, height_mm=math.nan, width_mm=math.nan, mass_g=math.nan)
        out.append(f)
    if bad:
        warnings.append(
            f"{path}: {bad} fruit with impossible sizes (zero or negative, not finite, or over {MAX_FRUIT_MM:g} mm) "
            "are counted but not sized"
        )
    return out
