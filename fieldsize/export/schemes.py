"""Size classes: mm bands given on the command line, or a named grade / tray scheme from a profile.

A class is the half-open interval [lower, upper); the first class starts at 0 and the last is open-ended.
The graded value of a fruit and its 1-sigma come from its fused size and 95% interval (sigma = ci95 / 1.96).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from pydantic import ValidationError

from fieldsize import profile as profiles
from fieldsize.errors import ConfigError
from fieldsize.export.runs import FruitRecord, Run
from fieldsize.profile import GradeScheme

AXES = ("width", "height", "max", "mean", "mass")
Z95 = 1.96


@dataclass(frozen=True)
class SizeClass:
    name: str
    lower: float
    upper: float  # inf for the last class


@dataclass(frozen=True)
class Scheme:
    name: str
    axis: str
    classes: tuple[SizeClass, ...]
    mass_length: str = "height"  # which size is L in the profile's mass model, for the sigma of the mass

    @property
    def unit(self) -> str:
        return "g" if self.axis == "mass" else "mm"

    def edges(self) -> np.ndarray:
        return np.array([c.lower for c in self.classes] + [self.classes[-1].upper])


def _classes(names_and_uppers: list[tuple[str, float]]) -> tuple[SizeClass, ...]:
    lower = 0.0
    out = []
    for name, upper in names_and_uppers:
        out.append(SizeClass(name, lower, upper))
        lower = upper
    return tuple(out)


def bands_scheme(bands: list[float], axis: str) -> Scheme:
    """Bands 40,50,60 -> <40, 40-50, 50-60, >=60 (in the axis unit)."""
    if axis not in AXES:
        raise ConfigError(f"--axis: unknown '{axis}', choose one of {', '.join(AXES)}")
    if not bands or any(b <= 0 or not math.isfinite(b) for b in bands) or any(a >= b for a, b in pairwise(bands)):
        raise ConfigError(f"--bands: need positive, increasing bounds, got {','.join(f'{b:g}' for b in bands)}")
    names = [f"<{bands[0]:g}"] + [f"{a:g}-{b:g}" for a, b in pairwise(bands)] + [f">={bands[-1]:g}"]
    return Scheme("bands", axis, _classes(list(zip(names, [*bands, math.inf]))))


def profile_scheme(name: str, grades: GradeScheme, mass_length: str = "height") -> Scheme:
    unit = "max_g" if grades.axis == "mass" else "max_mm"
    pairs = [(c.name, getattr(c, unit) if getattr(c, unit) is not None else math.inf) for c in grades.classes]
    return Scheme(name, grades.axis, _classes(pairs), mass_length)


def run_grades(run: Run) -> dict[str, GradeScheme]:
    """The run's profile's schemes: from the manifest, or for a manifest from before grades the profile itself."""
    recorded = run.profile.get("grades")
    if recorded is None and run.profile.get("name"):
        try:
            return profiles.load(run.profile["name"])[0].grades
        except ConfigError:
            return {}
    try:
        return {k: GradeScheme.model_validate(v) for k, v in (recorded or {}).items()}
    except ValidationError as exc:
        raise ConfigError(f"{run.path}/manifest.json: grades: {exc.errors()[0]['msg']}") from None


def _mass_length(run: Run) -> str:
    return (run.profile.get("mass") or {}).get("length", "height")


def choose_scheme(runs: list[Run], scheme: str | None, bands: list[float] | None, axis: str | None) -> Scheme:
    """Bands win; else the named scheme (from the runs' profiles, then any installed profile); else the first
    run's profile's first scheme."""
    if bands:
        return bands_scheme(bands, axis or "width")
    known: dict[str, tuple[GradeScheme, str]] = {}
    for run in runs:
        for name, grades in run_grades(run).items():
            known.setdefault(name, (grades, _mass_length(run)))
    if scheme is None:
        if not known:
            raise ConfigError("no size classes: give --bands, or --scheme, or add grades: to the run's profile")
        scheme = next(iter(known))
    if scheme not in known:
        for path in profiles.available().values():
            try:
                prof = profiles.load(str(path))[0]
            except ConfigError:
                continue
            for name, grades in prof.grades.items():
                known.setdefault(name, (grades, prof.mass.length if prof.mass else "height"))
    if scheme not in known:
        raise ConfigError(f"--scheme: unknown '{scheme}'; known: {', '.join(sorted(known)) or 'none'}")
    grades, mass_length = known[scheme]
    if axis is not None and axis != grades.axis:
        raise ConfigError(f"--axis {axis}: scheme '{scheme}' grades by {grades.axis}; use --bands for another axis")
    return profile_scheme(scheme, grades, mass_length)


def graded_values(fruits: list[FruitRecord], scheme: Scheme) -> tuple[np.ndarray, np.ndarray]:
    """Each fruit's value on the scheme's axis and its sigma (NaN where not sized)."""
    h = np.array([f.height_mm for f in fruits], float)
    w = np.array([f.width_mm for f in fruits], float)
    sh = np.array([f.height_ci95_mm for f in fruits], float) / Z95
    sw = np.array([f.width_ci95_mm for f in fruits], float) / Z95
    sized = np.array([f.sized for f in fruits], bool)
    if scheme.axis == "width":
        value, sigma = w, sw
    elif scheme.axis == "height":
        value, sigma = h, sh
    elif scheme.axis == "max":
        wider = w >= h
        value, sigma = np.where(wider, w, h), np.where(wider, sw, sh)
    elif scheme.axis == "mean":
        value, sigma = (h + w) / 2, np.hypot(sh, sw) / 2
    else:  # M = k L W^2: relative sigma^2 = (sL/L)^2 + (2 sW/W)^2
        value = np.array([f.mass_g for f in fruits], float)
        (length, sl), (width, swid) = ((h, sh), (w, sw)) if scheme.mass_length == "height" else ((w, sw), (h, sh))
        with np.errstate(divide="ignore", invalid="ignore"):
            sigma = value * np.hypot(sl / length, 2 * swid / width)
    value = np.where(sized, value, np.nan)
    return value, np.where(np.isfinite(sigma), sigma, 0.0)
