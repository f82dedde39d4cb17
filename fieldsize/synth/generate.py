"""Render a scenario frame by frame into a RealSense recording, its ground truth and a scene description."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import cv2
import numpy as np

from fieldsize.errors import ConfigError
from fieldsize.sources.rs_writer import RealSenseWriter
from fieldsize.synth import depth_model as dm
from fieldsize.synth.faults import CameraFaults
from fieldsize.synth.mount import MountPose
from fieldsize.synth.objects import Backdrop
from fieldsize.synth.raycast import bounding_spheres, render
from fieldsize.synth.rig import Pose, Rays, Rig, d435_rig
from fieldsize.synth.scenarios import FPS, SCENARIOS, Scene, wall_settings
from fieldsize.synth.shading import shade, specular_map
from fieldsize.synth.truth import TruthWriter, truth_rows

DEPTH_SCALE_M = 0.001  # the D435 default: depth in millimetres
OPTICS_BLUR_PX = 0.55  # the colour lens and demosaicing soften edges a little
MIN_EXPOSURE_GAIN, MAX_EXPOSURE_GAIN = 0.5, 4.0  # the colour camera's auto-exposure range about a nominal exposure
GENERATOR_VERSION = 1


@dataclass(frozen=True)
class GenerateResult:
    recording: Path
    truth: Path
    scene: Path
    frames: int
    fruit: int  # distinct fruit that appear in at least one frame


@dataclass(frozen=True, eq=False)
class _Geometry:
    """What does not change while the camera stands still: the clean colour image, truth, the depth prep."""

    colour: np.ndarray
    colour_noise_sigma: np.ndarray
    truth: list[dict[str, object]]
    depth: dm.PreparedDepth


def image_size(scenario: str, seed: int, width: int | None = None, height: int | None = None) -> tuple[int, int]:
    """The colour and depth size `generate` renders: as given, else the scenario's draw for the seed, else 640x480."""
    sizes = SCENARIOS[scenario].sizes
    if width is None and height is None and sizes:
        width, height = sizes[int(np.random.default_rng([seed, 2]).integers(len(sizes)))]
    return (640 if width is None else int(width)), (480 if height is None else int(height))


def output_paths(out: Path) -> tuple[Path, Path, Path]:
    """(recording, truth CSV, scene JSON) for a requested output path."""
    out = Path(out)
    if out.suffix == "":
        out = out.with_suffix(".db3")
    if out.suffix != ".db3":
        raise ConfigError(f"out: recordings are .db3 files, got '{out.name}'")
    return out, out.with_suffix(".truth.csv"), out.with_suffix(".scene.json")


def _render_geometry(scene: Scene, spheres: np.ndarray, pose: Pose, rig: Rig, rays: tuple[Rays, Rays],
                     model: dm.DepthModel) -> _Geometry:
    color_view = render(scene.objects, pose, rig.color, rays[0], spheres)
    colour = shade(color_view, scene.lighting, pose.world_to_camera()[0]) * np.float32(scene.exposure)
    colour = cv2.GaussianBlur(colour, (0, 0), OPTICS_BLUR_PX)
    length = int(round(scene.motion_blur_px))
    if length > 1:
        colour = cv2.blur(colour, (length, 1))
    gains = camera_gains(colour, scene.white_balance, scene.auto_exposure)
    depth_pose = pose.compose(rig.depth_to_color)
    seen_by_depth = [o for o in scene.objects if not (isinstance(o, Backdrop) and not o.depth_visible)]
    if len(seen_by_depth) < len(scene.objects):  # a sky: no depth there, and no mixed pixels at its edges
        depth_view = render(seen_by_depth, depth_pose, rig.depth, rays[1], bounding_spheres(seen_by_depth))
    else:
        depth_view = render(scene.objects, depth_pose, rig.depth, rays[1], spheres)
    specular = specular_map(depth_view, scene.lighting, depth_pose.world_to_camera()[0])
    curved = {i: roi for i, roi in depth_view.rois.items() if not isinstance(depth_view.objects[i], Backdrop)}
    prepared = dm.prepare(model, depth_view.z, depth_view.ids, curved, specular, rig.depth.fx)
    # The sensor's noise is that of the light it caught; the camera's gains amplify it with the signal.
    return _Geometry(colour * gains, _colour_noise_sigma(colour) * gains, truth_rows(0, color_view), prepared)


def camera_gains(colour: np.ndarray, white_balance: float, auto_exposure: float | None) -> np.ndarray:
    """Per-channel gains of the colour camera's auto white balance and auto exposure for one image.

    White balance pulls the channel means towards their grey by `white_balance` (0 none, 1 full grey
    world); exposure then scales the mean level to `auto_exposure`, within what a sensor's gain allows.
    """
    gains = np.ones(3, np.float32)
    means = np.maximum(colour.reshape(-1, 3).mean(axis=0), 1e-4)
    if white_balance > 0:
        gains *= (means.mean() / means) ** np.float32(white_balance)
    if auto_exposure is not None:
        level = float((means * gains).mean())
        gains *= np.float32(np.clip(auto_exposure / level, MIN_EXPOSURE_GAIN, MAX_EXPOSURE_GAIN))
    return gains.astype(np.float32)


def _colour_noise_sigma(clean: np.ndarray) -> np.ndarray:
    """Per-pixel sensor noise in 8-bit levels: shot-like noise growing with brightness over a read-noise floor."""
    return (255.0 * (0.005 + 0.012 * np.sqrt(np.clip(clean, 0.0, 1.0)))).astype(np.float32)


def _sensor_image(clean: np.ndarray, sigma: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    noise = rng.standard_normal(clean.shape, dtype=np.float32)
    noisy = cv2.scaleAdd(noise * sigma, 1.0, clean * np.float32(255.0))
    return cv2.convertScaleAbs(cv2.max(noisy, 0.0))  # rounds and saturates to 0..255


def generate(
    scenario: str,
    out: Path,
    frames: int | None = None,
    seed: int = 0,
    width: int | None = None,
    height: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    depth_model: dm.DepthModel | None = None,
    faults: CameraFaults | None = None,
    mount: MountPose | None = None,
    distances_mm: Sequence[float] | None = None,
    tilts_deg: Sequence[float] | None = None,
) -> GenerateResult:
    """Write `<out>.db3` (colour and depth streams), `<out>.truth.csv` and `<out>.scene.json`.

    The same scenario, seed, size and frame count give the same truth bytes and the same pixels. Without a
    width and height the size is 640x480, or, for a scenario with `sizes` (random), one of them drawn from
    the seed.
    `faults` makes the camera wrong on purpose (see `CameraFaults`); `mount` places the camera above the
    ground in the scenarios that take one (wall, ground). `distances_mm` and `tilts_deg` (wall only) replace
    the wall's default distances and tilts (`scenarios.wall_settings`).
    """
    spec = SCENARIOS.get(scenario)
    if spec is None:
        raise ConfigError(f"scenario: unknown '{scenario}', choose one of {', '.join(SCENARIOS)}")
    count = spec.default_frames if frames is None else int(frames)
    if count < 1:
        raise ConfigError(f"frames: must be at least 1, got {count}")
    width, height = image_size(scenario, seed, width, height)
    if width < 64 or height < 48:
        raise ConfigError(f"size: at least 64x48 pixels, got {width}x{height}")
    if mount is not None and not spec.mountable:
        mountable = ", ".join(name for name, s in SCENARIOS.items() if s.mountable)
        raise ConfigError(f"mount: scenario '{scenario}' has no ground to mount over; use {mountable}")
    targets = {k: v for k, v in (("distances_mm", distances_mm), ("tilts_deg", tilts_deg)) if v is not None}
    if targets and scenario != "wall":
        raise ConfigError(f"{', '.join(targets)}: only the 'wall' scenario takes a target distance or tilt")
    if targets:
        wall_settings(distances_mm, tilts_deg)  # checked before any file is written
    model = depth_model or dm.DepthModel()
    faults = faults or CameraFaults()
    recording, truth_path, scene_path = output_paths(out)
    rig = d435_rig(width, height)
    written = faults.written_rig(rig)
    build = partial(spec.build, mount=mount) if spec.mountable else spec.build
    if targets:
        build = partial(build, **targets)
    if spec.seeded:
        build = partial(build, seed=seed)
    scene = build(np.random.default_rng([seed, 0]), count, rig)
    rays = (Rays.of(rig.color), Rays.of(rig.depth))
    spheres = bounding_spheres(scene.objects)

    recording.parent.mkdir(parents=True, exist_ok=True)
    truth = TruthWriter(truth_path)
    last: tuple[Pose, _Geometry] | None = None
    try:
        with RealSenseWriter(recording, written.color, written.depth, written.depth_to_color, DEPTH_SCALE_M,
                             FPS) as writer:
            for i, pose in enumerate(scene.poses):
                if last is None or not pose.same_as(last[0]):
                    last = (pose, _render_geometry(scene, spheres, pose, rig, rays, model))
                geometry = last[1]
                rng = np.random.default_rng([seed, 1, i])
                colour = _sensor_image(geometry.colour, geometry.colour_noise_sigma, rng)
                # Quantising to units of DEPTH_SCALE_M / depth_scale reports every depth that much too long.
                depth = dm.measure(model, geometry.depth, rig.depth.fx, DEPTH_SCALE_M / faults.depth_scale, rng)
                writer.write(colour, depth, i / FPS)
                truth.write([{**row, "frame": i} for row in geometry.truth])
                if progress is not None:
                    progress(i + 1, count)
    finally:
        truth.close()
    _write_scene(scene_path, scenario, seed, count, rig, written, faults, model, scene)
    return GenerateResult(recording, truth_path, scene_path, count, len(truth.fruit_ids))


def _write_scene(path: Path, scenario: str, seed: int, frames: int, rig: Rig, written: Rig, faults: CameraFaults,
                 model: dm.DepthModel, scene: Scene) -> None:
    per_frame = []
    for i, pose in enumerate(scene.poses):
        entry: dict[str, object] = {"frame": i, "timestamp_s": i / FPS, "color_camera_pose": pose.to_dict()}
        if scene.frame_info:
            entry.update(scene.frame_info[i])
        per_frame.append(entry)
    doc = {
        "generator": f"fieldsize.synth v{GENERATOR_VERSION}",
        "scenario": scenario,
        "description": SCENARIOS[scenario].description,
        "seed": seed,
        "frames": frames,
        "fps": FPS,
        "depth_scale_m": DEPTH_SCALE_M,
        **written.to_dict(),  # the calibration the recording states
        "true_color_intrinsics": rig.color.to_dict(),  # what rendered it
        "true_depth_to_color": rig.depth_to_color.to_dict(),
        "faults": faults.to_dict(),
        "mount": None if scene.mount is None else scene.mount.to_dict(),
        **scene.top_level,
        "depth_model": model.to_dict(),
        "lighting": scene.lighting.to_dict(),
        "colour_motion_blur_px": scene.motion_blur_px,
        "world": "mm, x right, y down (vertical), z forward; each pose maps colour-camera points into the world",
        "scene": scene.info,
        "fruit": [
            {"fruit_id": f.fruit_id, "class_name": f.class_name, "ripeness": f.ripeness,
             "center_world_mm": f.center.tolist(), "height_mm": f.height_mm, "width_mm": f.width_mm}
            for f in scene.fruit
        ],
        "per_frame": per_frame,
    }
    path.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
