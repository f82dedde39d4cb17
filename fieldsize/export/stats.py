"""Statistics of one group of fruit on a scheme's axis, and the uncertainty of the class counts.

A fruit of size x +- sigma (normal, sigma = ci95 / 1.96) belongs to class [a, b) with probability
p = Phi((b - x) / sigma) - Phi((a - x) / sigma). Summed over fruit that is the expected count of the class;
the fruit are independent, so its variance is sum p (1 - p).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats as scipy_stats

from fieldsize.export.schemes import Z95, Scheme

PERCENTILES = (5, 25, 50, 75, 95)


def membership(values: np.ndarray, sigmas: np.ndarray, scheme: Scheme) -> np.ndarray:
    """(fruit, class) probabilities; a fruit without a sigma is all in its own class. Rows sum to 1."""
    edges = scheme.edges()
    values, sigmas = np.asarray(values, float), np.asarray(sigmas, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (edges[None, :] - values[:, None]) / sigmas[:, None]
    hard = (edges[None, :] <= values[:, None]).astype(float)  # Phi of a zero sigma: a step
    cdf = np.where(sigmas[:, None] > 0, scipy_stats.norm.cdf(z), 1.0 - hard)
    cdf[:, 0], cdf[:, -1] = 0.0, 1.0  # the first class starts at 0 and the last is open-ended
    return np.diff(cdf, axis=1)


def hard_classes(values: np.ndarray, scheme: Scheme) -> np.ndarray:
    """Index of each fruit's class by its measured value."""
    inner = scheme.edges()[1:-1]
    return np.searchsorted(inner, np.asarray(values, float), side="right")


@dataclass(frozen=True)
class Summary:
    """Numbers of one group of sized fruit on the axis (unit: the scheme's)."""

    count: int
    mean: float
    sd: float
    percentiles: dict[int, float]
    ci95_low: float
    ci95_high: float
    sample_size: int | None  # fruit to measure for a mean within +-error at 95% (seed 002 eq. 3)
    total_mass_g: float

    def to_dict(self) -> dict[str, float | int | None]:
        out: dict[str, float | int | None] = {
            "count": self.count, "mean": self.mean, "sd": self.sd, "ci95_low": self.ci95_low,
            "ci95_high": self.ci95_high, "sample_size": self.sample_size, "total_mass_g": self.total_mass_g,
        }
        out.update({f"p{p}": v for p, v in self.percentiles.items()})
        return out


def sample_size(sd: float, error: float) -> int | None:
    """n = (1.96 SD / e)^2, rounded up (seed 002 eq. 3)."""
    if not math.isfinite(sd) or error <= 0:
        return None
    return math.ceil((Z95 * sd / error) ** 2)


def summarize(values: np.ndarray, masses_g: np.ndarray, error: float) -> Summary:
    values = np.asarray(values, float)
    n = values.size
    mean = float(values.mean()) if n else math.nan
    sd = float(values.std(ddof=1)) if n > 1 else math.nan
    half = float(scipy_stats.t.ppf(0.975, n - 1) * sd / math.sqrt(n)) if n > 1 else math.nan
    pct = {p: float(np.percentile(values, p)) if n else math.nan for p in PERCENTILES}
    masses = np.asarray(masses_g, float)
    return Summary(n, mean, sd, pct, mean - half, mean + half, sample_size(sd, error), float(np.nansum(masses)))
