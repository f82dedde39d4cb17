"""Shared test fixtures. pyrealsense2, onnxruntime and rerun write into $HOME, so every test gets its own."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(autouse=True)
def _isolated_home(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> Path:
    home = tmp_path_factory.mktemp("home")
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("XDG_CACHE_HOME", str(home / ".cache"))
    return home


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"third-party test data not found at {SHARED_DATA} (see shared/data/PROVENANCE.md)")
    return SHARED_DATA


@pytest.fixture(scope="session")
def lab_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small synthetic `lab` recording (7 fruit, 6 frames) with its truth CSV beside it."""
    from fieldsize.synth import generate

    folder = tmp_path_factory.mktemp("lab")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(folder))
        result = generate("lab", folder / "lab.db3", frames=6, seed=3)
    return result.recording
