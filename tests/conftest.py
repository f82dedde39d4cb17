"""Shared test fixtures. pyrealsense2, onnxruntime and rerun write into $HOME, so every test gets its own."""

from __future__ import annotations

import dataclasses
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from fieldsize.types import CameraIntrinsics, Detections, Frame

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


def _generated(tmp_path_factory: pytest.TempPathFactory, scenario: str, name: str, **options) -> Path:
    """A synthetic recording made once for the test session (the synth writes into HOME's cache)."""
    from fieldsize.synth import generate

    folder = tmp_path_factory.mktemp(name)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(folder))
        return generate(scenario, folder / f"{name}.db3", **options).recording


@pytest.fixture(scope="session")
def lab_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small synthetic `lab` recording (7 fruit, 6 frames) with its truth CSV beside it."""
    return _generated(tmp_path_factory, "lab", "lab", frames=6, seed=3)


@pytest.fixture(scope="session")
def row_60(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 60-frame synthetic 640x480 row (seed 2), shared by the tests that survey and rebuild one."""
    return _generated(tmp_path_factory, "row", "row_60", frames=60, seed=2)


@pytest.fixture(scope="session")
def small_row_120(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A synthetic row long enough (120 small 160x120 frames) to be signalled mid-run."""
    return _generated(tmp_path_factory, "row", "small_row_120", frames=120, seed=0, width=160, height=120)


# ---------------------------------------------------------------- factories for synthetic frames
# Plain functions, not fixtures, so that test modules can build module-level constants with them:
# `from conftest import make_frame, make_intrinsics`.


def make_intrinsics(
    width: int = 640,
    height: int = 480,
    fx: float = 615.0,
    fy: float | None = None,
    *,
    cx: float | None = None,
    cy: float | None = None,
    coeffs: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0),
) -> CameraIntrinsics:
    """A pinhole camera (a D435's colour camera at 640x480 by default).

    `fy` defaults to `fx`; the principal point to the middle of the image in pixel-centre coordinates,
    ((width - 1) / 2, (height - 1) / 2), so an image's central pixel(s) lie on the optical axis.
    """
    return CameraIntrinsics(
        width,
        height,
        fx,
        fx if fy is None else fy,
        (width - 1) / 2 if cx is None else cx,
        (height - 1) / 2 if cy is None else cy,
        coeffs,
    )


def make_frame(
    color: np.ndarray | None = None,
    depth: np.ndarray | None = None,
    *,
    depth_mm: np.ndarray | float | None = None,
    intrinsics: CameraIntrinsics | None = None,
    index: int = 0,
    timestamp_s: float | None = None,
    depth_scale: float = 0.001,
) -> Frame:
    """A Frame of test images, its size that of `intrinsics` (default `make_intrinsics()`).

    `color`: (H, W, 3) uint8 RGB, default black. Depth is either `depth`, raw sensor units (uint16), or
    `depth_mm`, millimetres (a scalar or an array, broadcast to the image) rounded to the nearest unit of
    `depth_scale`; neither gives a frame with no depth at all. The timestamp is that of frame `index` of a
    30 fps recording unless given.
    """
    intr = make_intrinsics() if intrinsics is None else intrinsics
    shape = (intr.height, intr.width)
    if depth is not None and depth_mm is not None:
        raise TypeError("make_frame: give depth (raw units) or depth_mm, not both")
    if depth_mm is not None:
        mm = np.broadcast_to(np.asarray(depth_mm, float), shape)
        depth = np.round(mm / (depth_scale * 1000.0)).astype(np.uint16)
    elif depth is None:
        depth = np.zeros(shape, np.uint16)
    color = np.zeros((*shape, 3), np.uint8) if color is None else color
    timestamp_s = index / 30.0 if timestamp_s is None else timestamp_s
    return Frame(index, timestamp_s, color, depth, depth_scale, intr)


def with_depth(frame: Frame, depth: np.ndarray) -> Frame:
    """The same frame (colour, camera, index, time) with other raw depth."""
    return dataclasses.replace(frame, depth=depth)


def flat_wall_mm(intrinsics: CameraIntrinsics, distance_mm: float) -> np.ndarray:
    """Depth (mm, float) of a fronto-parallel wall at `distance_mm` filling the image."""
    return np.full((intrinsics.height, intrinsics.width), float(distance_mm))


def sphere_depth_mm(
    intrinsics: CameraIntrinsics, center_mm: np.ndarray, radius_mm: float
) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast depth (z, mm) of a sphere through every pixel centre (inf where missed), and the pixels that hit it."""
    v, u = np.mgrid[0 : intrinsics.height, 0 : intrinsics.width]
    center = np.asarray(center_mm, float)
    rx, ry = (u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy
    a = rx**2 + ry**2 + 1.0
    b = rx * center[0] + ry * center[1] + center[2]
    disc = b * b - a * (center @ center - radius_mm**2)
    hit = disc >= 0
    return np.where(hit, (b - np.sqrt(np.maximum(disc, 0.0))) / a, np.inf), hit


def sphere_on_wall_mm(
    intrinsics: CameraIntrinsics, center_mm: np.ndarray, radius_mm: float, wall_mm: float
) -> tuple[np.ndarray, np.ndarray]:
    """Depth (mm, float) of a ray-cast sphere in front of a flat wall at `wall_mm`, and the sphere's silhouette."""
    depth = flat_wall_mm(intrinsics, wall_mm)
    z, hit = sphere_depth_mm(intrinsics, center_mm, radius_mm)
    depth[hit] = z[hit]
    return depth, hit


def make_detections(*xyxy: Sequence[float] | np.ndarray, class_name: str = "fruit", mask: np.ndarray | None = None) -> Detections:
    """One detection per box (x1, y1, x2, y2), all of `class_name` (class id 0) with confidence 1."""
    n = len(xyxy)
    return Detections(
        np.array(xyxy, float), np.ones(n), np.zeros(n, np.int64), np.full(n, class_name, dtype=object), mask=mask
    )


def assert_one_line_error(result, *fragments) -> None:
    """A CLI result that failed with one `error: ...` line holding every fragment, and no traceback."""
    assert result.exit_code != 0, result.output
    text = result.output.strip()
    assert "Traceback" not in text, text
    lines = [line for line in text.splitlines() if line.strip()]
    assert len(lines) == 1, text
    assert lines[0].startswith("error: "), text
    for fragment in fragments:
        assert fragment in lines[0], text


def detections_only(run: Path, into: Path) -> Path:
    """A copy of a run's detections.csv and manifest.json alone in `into` (what `fieldsize fuse` rebuilds from)."""
    into.mkdir()
    for name in ("detections.csv", "manifest.json"):
        shutil.copy(run / name, into / name)
    return into
