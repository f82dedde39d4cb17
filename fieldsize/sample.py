"""The built-in sample recording: a synthetic `row` survey, generated once into the user's cache."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

SAMPLE_SCENARIO = "row"
SAMPLE_FRAMES = 120
SAMPLE_SEED = 7
SAMPLE_VERSION = 1  # bump when the generator changes what the sample looks like


def cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "fieldsize"


def sample_path() -> Path:
    return cache_dir() / "samples" / f"{SAMPLE_SCENARIO}-s{SAMPLE_SEED}-n{SAMPLE_FRAMES}-v{SAMPLE_VERSION}.db3"


def ensure_sample(progress: Callable[[int, int], None] | None = None) -> Path:
    """Path of the sample recording, generating it (about a minute) the first time."""
    path = sample_path()
    if path.is_file() and path.with_suffix(".truth.csv").is_file():
        return path
    from fieldsize.synth import generate

    tmp = path.with_name(path.stem + ".partial.db3")
    result = generate(SAMPLE_SCENARIO, tmp, frames=SAMPLE_FRAMES, seed=SAMPLE_SEED, progress=progress)
    for produced, final in (
        (result.truth, path.with_suffix(".truth.csv")),
        (result.scene, path.with_suffix(".scene.json")),
        (result.recording, path),
    ):
        os.replace(produced, final)
    return path
