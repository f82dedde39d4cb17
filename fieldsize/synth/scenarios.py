"""The scenes: a controlled lab, a plant in the field, a camera driven along a row, randomised hard scenes
(`random`: brown or sky backgrounds, harsh light, touching fruit, fruit-coloured distractors), and the
calibration targets: a depth wall, a ChArUco board, the ground under a mounted camera.

Each builder takes a random generator, the frame count and the rig (and, where `Scenario.mountable`, a
`MountPose` keyword; where `Scenario.seeded`, the seed) and returns a `Scene`: static world objects (mm;
x right, y down, z away from the camera at the start) and the colour camera's pose per frame.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fieldsize.errors import ConfigError
from fieldsize.synth import plants
from fieldsize.synth.mount import MOUNT_TO_SCENE, MountPose
from fieldsize.synth.objects import Backdrop, Fruit, SceneObject, Stem
from fieldsize.synth.rig import Pose, Rig
from fieldsize.synth.shading import Lighting
from fieldsize.synth.texture import (
    bark,
    brown_soil,
    charuco_plate,
    dead_leaves,
    foliage,
    painted,
    plain_board,
    sand,
    sky,
    soil,
    speckle_target,
)

FPS = 30


@dataclass(frozen=True, eq=False)
class Scene:
    objects: list[SceneObject]
    poses: list[Pose]
    lighting: Lighting
    exposure: float = 1.0
    motion_blur_px: float = 0.0  # horizontal smear of the colour image (the colour camera's exposure)
    # The colour camera's own corrections, as a D435 applies them by default (off in the fixed scenarios):
    # grey-world white balance of this strength (0 none, 1 full) and auto-exposure to this mean level.
    white_balance: float = 0.0
    auto_exposure: float | None = None
    frame_info: list[dict[str, Any]] = field(default_factory=list)  # per-frame extras for the scene JSON
    info: dict[str, Any] = field(default_factory=dict)
    top_level: dict[str, Any] = field(default_factory=dict)  # extra top-level scene JSON keys (the board spec)
    mount: MountPose | None = None

    @property
    def fruit(self) -> list[Fruit]:
        return [o for o in self.objects if isinstance(o, Fruit)]


@dataclass(frozen=True)
class Scenario:
    description: str
    default_frames: int
    build: Callable[..., Scene]  # (rng, frames, rig), plus mount=MountPose | None where mountable
    mountable: bool = False
    # Colour/depth sizes (width, height) drawn per seed when `generate` is given none; None: 640x480.
    sizes: tuple[tuple[int, int], ...] | None = None
    seeded: bool = False  # build also takes seed=int (to cycle through its variants)


def _light(x: float, y: float, z: float, ambient: float, diffuse: float,
           colour: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> Lighting:
    d = np.array([x, y, z])
    return Lighting(d / np.linalg.norm(d), ambient, diffuse, colour)


def _backdrop(z_mm: float, texture: Any, x_mm: float = 0.0) -> Backdrop:
    return Backdrop(np.array([x_mm, 0.0, z_mm]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), texture)


def _pixel_point(rig: Rig, u: float, v: float, z: float) -> np.ndarray:
    c = rig.color
    return np.array([(u - c.cx) / c.fx * z, (v - c.cy) / c.fy * z, z])


def _random_point(rng: np.random.Generator, rig: Rig, spread: tuple[float, float], z: float) -> np.ndarray:
    """A point at depth z seen at a random pixel; `spread` (low, high) is a share of the image on each axis."""
    w, h = rig.color.width, rig.color.height
    return _pixel_point(rig, rng.uniform(spread[0] * w, spread[1] * w), rng.uniform(spread[0] * h, spread[1] * h), z)


def _view_box(rig: Rig, obj: SceneObject) -> tuple[float, float, float, float]:
    box = obj.in_camera(np.eye(3), np.zeros(3)).image_box(rig.color)
    assert box is not None  # placements keep everything well in front of the camera
    return box


def _overlap(a: tuple[float, ...], b: tuple[float, ...], gap: float = 0.0) -> bool:
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def build_lab(rng: np.random.Generator, frames: int, rig: Rig) -> Scene:
    """Seven tomatoes in front of a plain board, none touching another in the image; static camera."""
    w, h = rig.color.width, rig.color.height
    wall_z = rng.uniform(1300.0, 1600.0)
    objects: list[SceneObject] = [_backdrop(wall_z, plain_board(rng, (4000.0, 3200.0)))]
    fruit: list[Fruit] = []
    boxes: list[tuple[float, float, float, float]] = []
    gap = 0.02 * w
    for _ in range(2000):
        if len(fruit) == 7:
            break
        z = rng.uniform(300.0, 800.0)
        stage = plants.choose_stage(rng, {"ripe": 0.5, "half_ripe": 0.35, "breaker": 0.15})
        candidate = plants.make_tomato(rng, len(fruit) + 1, _random_point(rng, rig, (0.0, 1.0), z), stage)
        x1, y1, x2, y2 = _view_box(rig, candidate)
        y1 -= 25.0 * rig.color.fy / z  # room for the stalk
        if x1 < gap or y1 < gap or x2 > w - 1 - gap or y2 > h - 1 - gap:
            continue
        if any(_overlap((x1, y1, x2, y2), b, gap) for b in boxes):
            continue
        fruit.append(candidate)
        boxes.append((x1, y1, x2, y2))
    objects += fruit
    objects += [plants.pedicel(rng, f) for f in fruit]
    return Scene(objects, [Pose.identity()] * frames, _light(-0.35, -0.55, -0.75, 0.35, 0.75), exposure=1.05,
                 info={"wall_z_mm": wall_z})


def build_field(rng: np.random.Generator, frames: int, rig: Rig) -> Scene:
    """A tomato plant: fruit among stems and leaves, some fruit partly behind a leaf; static camera."""
    back_z = rng.uniform(1300.0, 1700.0)
    objects: list[SceneObject] = [_backdrop(back_z, foliage(rng, (4200.0, 3400.0)))]
    fruit = _field_fruit(rng, rig, int(rng.integers(8, 13)))
    objects += fruit
    objects += [plants.pedicel(rng, f) for f in fruit]
    objects += _main_stems(rng, rig, fruit)
    # A leaf in front of about half the fruit, sized and offset to hide 10-60 % of it.
    objects += [_occluding_leaf(rng, rig, f, rng.uniform(0.1, 0.6)) for f in fruit if rng.random() < 0.55]
    objects += _clutter_leaves(rng, rig, fruit, int(rng.integers(28, 40)))
    return Scene(objects, [Pose.identity()] * frames, _light(0.3, -0.7, -0.6, 0.4, 0.7, (1.0, 1.0, 0.95)),
                 info={"backdrop_z_mm": back_z})


def _field_fruit(rng: np.random.Generator, rig: Rig, count: int) -> list[Fruit]:
    """Fruit 300-900 mm away, apart in space and never much more than a third behind each other."""
    weights = {"green": 0.3, "breaker": 0.2, "half_ripe": 0.2, "ripe": 0.3}
    fruit: list[Fruit] = []
    for _ in range(3000):
        if len(fruit) == count:
            break
        point = _random_point(rng, rig, (0.07, 0.93), rng.uniform(300.0, 900.0))
        candidate = plants.make_tomato(rng, len(fruit) + 1, point, plants.choose_stage(rng, weights))
        if not plants.clear_of_fruit(candidate.center, max(candidate.radii), fruit, gap_mm=8.0):
            continue
        box = _view_box(rig, candidate)
        centre, radius = np.array([box[0] + box[2], box[1] + box[3]]) / 2, (box[2] - box[0]) / 2
        crowded = False
        for other in (_view_box(rig, f) for f in fruit):
            other_centre = np.array([other[0] + other[2], other[1] + other[3]]) / 2
            crowded |= bool(np.linalg.norm(centre - other_centre) < 0.7 * (radius + (other[2] - other[0]) / 2))
        if not crowded:
            fruit.append(candidate)
    return fruit


def _main_stems(rng: np.random.Generator, rig: Rig, fruit: list[Fruit]) -> list[SceneObject]:
    """One to three near-vertical stems spanning the image height, clear of the fruit."""
    stems: list[SceneObject] = []
    for _ in range(int(rng.integers(1, 4))):
        z = rng.uniform(650.0, 1150.0)
        x = (rng.uniform(0.1, 0.9) * rig.color.width - rig.color.cx) / rig.color.fx * z
        top = np.array([x + rng.normal(0, 30), -0.75 * z, z + rng.normal(0, 30)])
        bottom = np.array([x + rng.normal(0, 30), 0.75 * z, z + rng.normal(0, 30)])
        radius = rng.uniform(5.0, 8.0)
        if all(plants.segment_distance(f.center, top, bottom) > max(f.radii) + radius + 5 for f in fruit):
            stems.append(plants.make_stem(rng, top, bottom, radius))
    return stems


def _clutter_leaves(rng: np.random.Generator, rig: Rig, fruit: list[Fruit], count: int) -> list[SceneObject]:
    """Leaves that touch no fruit and hide none: behind the fruit they overlap in the image, or beside them."""
    boxes = [(_view_box(rig, f), f) for f in fruit]
    leaves: list[SceneObject] = []
    for _ in range(600):
        if len(leaves) == count:
            break
        leaf = plants.make_leaf(rng, _random_point(rng, rig, (-0.1, 1.1), rng.uniform(350.0, 1250.0)))
        if not plants.clear_of_fruit(leaf.center, leaf.half_length, fruit):
            continue
        box = _view_box(rig, leaf)
        nearest = leaf.center[2] - leaf.half_length
        if not any(_overlap(box, b) and nearest < f.center[2] for b, f in boxes):
            leaves.append(leaf)
    return leaves


def _occluding_leaf(rng: np.random.Generator, rig: Rig, fruit: Fruit, fraction: float) -> SceneObject:
    """A leaf between the camera and `fruit`, shifted sideways so that it covers about `fraction` of it."""
    max_tilt = 20.0
    half_length = rng.uniform(max(35.0, 0.8 * max(fruit.radii)), 75.0)
    half_width = half_length * 0.5
    gap = rng.uniform(20.0, 70.0) + math.sin(math.radians(max_tilt)) * half_length
    z = max(fruit.center[2] - fruit.radii[0] - gap, 150.0)
    f = rig.color.fx
    fruit_r = f * fruit.radii[0] / fruit.center[2]
    cover_r = f * math.sqrt(half_length * half_width) / z
    distance = plants.offset_for_coverage(fruit_r, cover_r, fraction)
    angle = rng.uniform(0, 2 * np.pi)
    u = f * fruit.center[0] / fruit.center[2] + rig.color.cx + distance * math.cos(angle)
    v = rig.color.fy * fruit.center[1] / fruit.center[2] + rig.color.cy + distance * math.sin(angle)
    return plants.make_leaf(rng, _pixel_point(rig, u, v, z), max_tilt_deg=max_tilt, half_length=half_length)


def build_row(rng: np.random.Generator, frames: int, rig: Rig) -> Scene:
    """A camera driven along a greenhouse row: plants every ~0.5 m with trusses of fruit, leaves, a far row."""
    speed = rng.uniform(300.0, 500.0)  # mm/s
    step = speed / FPS
    length = step * (frames - 1)
    row_z = rng.uniform(680.0, 800.0)  # the main stems; trusses bring fruit 90-180 mm nearer
    margin = 0.5 * rig.color.width / rig.color.fx * (row_z + 300.0) + 150.0
    back_z = row_z + rng.uniform(600.0, 900.0)
    half_depth_view = 0.5 * rig.depth.width / rig.depth.fx * back_z
    texture = foliage(rng, (length + 2 * half_depth_view + 800.0, back_z * rig.depth.height / rig.depth.fy + 800.0))
    objects: list[SceneObject] = [_backdrop(back_z, texture, x_mm=length / 2)]
    weights = {"green": 0.35, "breaker": 0.15, "half_ripe": 0.2, "ripe": 0.3}
    fruit: list[Fruit] = []
    stems: list[SceneObject] = []
    plant_x: list[float] = []
    x = -margin + rng.uniform(0.0, 200.0)
    while x < length + margin:
        plant_x.append(x)
        x += rng.uniform(400.0, 560.0)
    for px in plant_x:
        stem_top = np.array([px + rng.normal(0, 20), -800.0, row_z + rng.normal(0, 25)])
        stem_bottom = np.array([px + rng.normal(0, 20), 800.0, row_z + rng.normal(0, 25)])
        stems.append(plants.make_stem(rng, stem_top, stem_bottom, rng.uniform(6.0, 9.0)))
        for _ in range(1 + int(rng.random() < 0.6)):
            stems += _truss(rng, stem_top, stem_bottom, fruit, weights)
    leaves: list[SceneObject] = []
    for px in plant_x:
        for _ in range(int(rng.integers(22, 32))):
            for _ in range(30):
                centre = np.array([px + rng.uniform(-320, 320), rng.uniform(-520, 520), row_z + rng.uniform(-170, 150)])
                leaf = plants.make_leaf(rng, centre)
                if plants.clear_of_fruit(leaf.center, leaf.half_length, fruit):
                    leaves.append(leaf)
                    break
    objects += fruit + stems + leaves
    poses = []
    phase = rng.uniform(0, 2 * np.pi, 3)
    for i in range(frames):
        yaw = math.radians(0.4) * math.sin(2 * np.pi * i / 97 + phase[0])
        pitch = math.radians(0.3) * math.sin(2 * np.pi * i / 61 + phase[1])
        position = np.array([i * step, 4.0 * math.sin(2 * np.pi * i / 45 + phase[2]), 0.0])
        poses.append(Pose(_rotation_y(yaw) @ _rotation_x(pitch), position))
    exposure_s = 0.004
    blur = speed * exposure_s * rig.color.fx / row_z
    return Scene(objects, poses, _light(-0.2, -0.8, -0.5, 0.45, 0.6, (1.0, 0.98, 0.92)), exposure=1.0,
                 motion_blur_px=blur,
                 info={"speed_mm_s": speed, "row_z_mm": row_z, "backdrop_z_mm": back_z, "plants": len(plant_x),
                       "colour_exposure_s": exposure_s})


def _truss(rng: np.random.Generator, stem_top: np.ndarray, stem_bottom: np.ndarray, fruit: list[Fruit],
           weights: dict[str, float]) -> list[SceneObject]:
    """A truss stalk from the main stem towards the aisle with 2-4 fruit hanging from it (appended to `fruit`)."""
    y = rng.uniform(-210.0, 90.0)
    start = stem_top + (y - stem_top[1]) / (stem_bottom[1] - stem_top[1]) * (stem_bottom - stem_top)
    end = start + np.array([rng.uniform(-200, 200), rng.uniform(10, 40), -rng.uniform(90, 180)])
    parts: list[SceneObject] = [plants.make_stem(rng, start, end, rng.uniform(2.5, 3.5))]
    for _ in range(int(rng.integers(2, 5))):
        for _ in range(6):
            attach = start + rng.uniform(0.45, 1.0) * (end - start)
            height = rng.uniform(*plants.TOMATO_HEIGHT_MM)
            hanging = np.array([rng.normal(0, 18), height / 2 + rng.uniform(18, 38), rng.normal(0, 18)])
            candidate = plants.make_tomato(rng, len(fruit) + 1, attach + hanging, plants.choose_stage(rng, weights),
                                           height_mm=height)
            radius = max(candidate.radii)
            if (plants.segment_distance(candidate.center, stem_top, stem_bottom) > radius + 14
                    and plants.clear_of_fruit(candidate.center, radius, fruit, gap_mm=3.0)):
                fruit.append(candidate)
                parts.append(plants.pedicel(rng, candidate, attach))
                break
    return parts


def _rotation_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rotation_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rotation_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _plane_in_camera(pose: Pose, plane: Backdrop) -> tuple[np.ndarray, float]:
    """(unit normal pointing away from the camera, distance mm) with n . p = distance on the plane."""
    r, t = pose.world_to_camera()
    normal = r @ plane.normal_vector
    return normal, float(normal @ (r @ plane.point + t))


def _ground(rng: np.random.Generator, below_mm: float) -> Backdrop:
    """Flat soil `below_mm` under the world origin (world y points down)."""
    return Backdrop(np.array([0.0, below_mm, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]),
                    soil(rng, (6000.0, 6000.0)))


WALL_DISTANCES_MM = (400.0, 600.0, 800.0, 1000.0, 1250.0, 1500.0, 2000.0)
WALL_TILTS_DEG = (0.0, 15.0, 30.0)
WALL_DISTANCE_RANGE_MM = (200.0, 4000.0)
WALL_MAX_TILT_DEG = 80.0


def wall_settings(distances_mm: Sequence[float] | None = None,
                  tilts_deg: Sequence[float] | None = None) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The wall's distances and tilts: the defaults (all seven distances, three tilts), or those given, checked.

    Given distances alone, the target faces the camera (tilt 0); given tilts alone, it stands at every
    default distance. A ConfigError (one line) for a distance outside WALL_DISTANCE_RANGE_MM or a tilt
    not within +-WALL_MAX_TILT_DEG."""
    if distances_mm is not None and tilts_deg is None:
        tilts_deg = (0.0,)
    distances = tuple(float(d) for d in (WALL_DISTANCES_MM if distances_mm is None else distances_mm))
    tilts = tuple(float(t) for t in (WALL_TILTS_DEG if tilts_deg is None else tilts_deg))
    low, high = WALL_DISTANCE_RANGE_MM
    for d in distances:
        if not low <= d <= high:
            raise ConfigError(f"wall distance: {d:g} mm is outside {low:g}-{high:g} mm (the synthetic target "
                              "fills the central view only in that range)")
    for t in tilts:
        if not abs(t) <= WALL_MAX_TILT_DEG:
            raise ConfigError(f"wall tilt: {t:g} deg is outside -{WALL_MAX_TILT_DEG:g}..{WALL_MAX_TILT_DEG:g} deg "
                              "(the target must face the camera)")
    if not distances or not tilts:
        raise ConfigError("wall: at least one distance and one tilt")
    return distances, tilts


def build_wall(rng: np.random.Generator, frames: int, rig: Rig, mount: MountPose | None = None,
               distances_mm: Sequence[float] | None = None, tilts_deg: Sequence[float] | None = None) -> Scene:
    """A speckle target filling the view at each distance (on the optical axis) and tilt about the vertical.

    Poses run tilt by tilt, each through all distances; with fewer frames than poses the first ones are used,
    with more each pose is held for several frames (new noise each frame). With a mount the camera is also
    pitched and rolled and stands `height_mm` above flat ground (seen below the wall where it is near enough);
    the plane's tilt_deg is then the angle between its normal and the optical axis. `distances_mm` and
    `tilts_deg` replace the default poses (see `wall_settings`): one distance and one tilt make a recording
    for `calibrate depth-quality`, or one input of `calibrate distance`.
    """
    distances, tilts = wall_settings(distances_mm, tilts_deg)
    target = Backdrop(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]),
                      speckle_target(rng, (2400.0, 2400.0)))
    objects: list[SceneObject] = [target]
    level = np.eye(3)
    if mount is not None:
        objects.append(_ground(rng, mount.height_mm))
        level = mount.scene_rotation()
    settings = [(d, t) for t in tilts for d in distances]
    poses, info = [], []
    for i in range(frames):
        k = i if frames <= len(settings) else i * len(settings) // frames
        distance, tilt = settings[k]
        theta = math.radians(tilt)
        camera_to_world = _rotation_y(theta).T @ level  # level: the plane normal seen is (sin t, 0, cos t)
        centre = np.array([173.0 * k, 61.0 * k if mount is None else 0.0, -distance * math.cos(theta)])
        pose = Pose(camera_to_world, centre)
        normal, plane_distance = _plane_in_camera(pose, target)
        poses.append(pose)
        seen_tilt = tilt if mount is None else float(np.degrees(np.arccos(normal[2])))
        info.append({"plane": {"normal": normal.tolist(), "distance_mm": plane_distance,
                               "z_on_axis_mm": plane_distance / normal[2], "tilt_deg": seen_tilt}})
    return Scene(objects, poses, _light(0.0, -0.3, -1.0, 0.4, 0.6), exposure=1.0, frame_info=info, mount=mount,
                 info={"distances_mm": list(distances), "tilts_deg": list(tilts)})


def build_ground(rng: np.random.Generator, frames: int, rig: Rig, mount: MountPose | None = None) -> Scene:
    """A mounted camera (default `MountPose()`) over flat soil with sparse grass, foliage far ahead; static.

    World origin on the ground below the camera; each frame's 'plane' is the ground in the colour camera
    frame (normal pointing down, away from the camera; distance = the mount height).
    """
    mount = mount or MountPose()
    ground = _ground(rng, 0.0)
    back_z = rng.uniform(4500.0, 6500.0)
    objects: list[SceneObject] = [ground, _backdrop(back_z, foliage(rng, (4000.0, 2400.0), mm_per_px=4.0))]
    pose = Pose(mount.scene_rotation(), MOUNT_TO_SCENE @ np.array([0.0, 0.0, mount.height_mm]))
    normal, distance = _plane_in_camera(pose, ground)
    plane = {"normal": normal.tolist(), "distance_mm": distance,
             "z_on_axis_mm": distance / normal[2] if normal[2] > 0 else None,
             "tilt_deg": float(np.degrees(np.arccos(normal[2])))}
    return Scene(objects, [pose] * frames, _light(0.25, -1.0, -0.35, 0.45, 0.6, (1.0, 0.98, 0.92)),
                 frame_info=[{"plane": plane}] * frames, info={"backdrop_z_mm": back_z}, mount=mount)


BOARD_SQUARES = (7, 5)
BOARD_SQUARE_MM = 40.0
BOARD_MARKER_MM = 30.0
BOARD_DICTIONARY = "DICT_5X5_100"
BOARD_PLATE_MARGIN_MM = 15.0
BOARD_DISTANCES_MM = (400.0, 1200.0)
BOARD_MAX_TILT_DEG = 40.0


def build_board(rng: np.random.Generator, frames: int, rig: Rig) -> Scene:
    """A ChArUco board on a white plate, one pose per frame: 400-1200 mm, tilted, anywhere in the view.

    The world is the board's frame (OpenCV's object points: origin at the board's top-left outer corner,
    x along the squares' columns, y down the rows, z into the board); a wall stands 500-900 mm behind it.
    """
    size = (BOARD_SQUARES[0] * BOARD_SQUARE_MM, BOARD_SQUARES[1] * BOARD_SQUARE_MM)
    half = (size[0] / 2 + BOARD_PLATE_MARGIN_MM, size[1] / 2 + BOARD_PLATE_MARGIN_MM)
    texture = charuco_plate(BOARD_SQUARES, BOARD_SQUARE_MM, BOARD_MARKER_MM, BOARD_DICTIONARY, BOARD_PLATE_MARGIN_MM)
    centre = np.array([size[0] / 2, size[1] / 2, 0.0])
    forward, right = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    plate = Backdrop(centre, forward, right, texture, half_extent_mm=half)
    wall = Backdrop(centre + rng.uniform(500.0, 900.0) * forward, forward, right, plain_board(rng, (4000.0, 3200.0)))
    distances = rng.permutation(np.linspace(*BOARD_DISTANCES_MM, frames))
    poses, info = [], []
    for distance in distances:
        rotation, origin = _board_pose(rng, rig, half, centre, float(distance))
        poses.append(Pose(rotation.T, -rotation.T @ origin))
        info.append({"board_pose": {"rotation": rotation.tolist(), "translation_mm": origin.tolist()}})
    spec = {"kind": "charuco", "squares": list(BOARD_SQUARES), "square_mm": BOARD_SQUARE_MM,
            "marker_mm": BOARD_MARKER_MM, "dictionary": BOARD_DICTIONARY, "plate_margin_mm": BOARD_PLATE_MARGIN_MM,
            "frame": "origin at the top-left outer corner, x along the columns, y down the rows, z into the "
                     "board (cv2.aruco.CharucoBoard object points, mm); board_pose: p_color = R p_board + t"}
    return Scene([plate, wall], poses, _light(-0.3, -0.4, -1.0, 0.45, 0.55), frame_info=info, top_level={"board": spec})


def _board_pose(rng: np.random.Generator, rig: Rig, half: tuple[float, float], centre: np.ndarray,
                distance: float) -> tuple[np.ndarray, np.ndarray]:
    """(R, t), p_color = R p_board + t: a random tilt and spot in the view with the whole plate inside it."""
    c = rig.color
    corners = np.array([[sx * half[0], sy * half[1], 0.0] for sx in (-1, 1) for sy in (-1, 1)])
    margin = 0.02 * c.width
    tilt = math.radians(BOARD_MAX_TILT_DEG)
    rotation, middle = np.eye(3), _pixel_point(rig, c.cx, c.cy, distance)
    for _ in range(500):
        candidate = (_rotation_z(rng.uniform(-0.35, 0.35)) @ _rotation_y(rng.uniform(-tilt, tilt))
                     @ _rotation_x(rng.uniform(-tilt, tilt)))
        spot = _random_point(rng, rig, (0.12, 0.88), distance)
        pts = corners @ candidate.T + spot
        u = c.fx * pts[:, 0] / pts[:, 2] + c.cx
        v = c.fy * pts[:, 1] / pts[:, 2] + c.cy
        if u.min() > margin and v.min() > margin and u.max() < c.width - 1 - margin and v.max() < c.height - 1 - margin:
            rotation, middle = candidate, spot
            break
    return rotation, middle - rotation @ centre


# Randomised scenes (issue 10): every seed draws its background, light, fruit, clusters, distractors and
# image size, none of them chosen to suit the methods. Static camera; the truth lists the fruit only.

RANDOM_SCENES_VERSION = 7  # bump on any change to what a seed draws (benchmark caches are keyed on it)
RANDOM_BACKGROUNDS = ("soil", "bark", "dead_leaves", "sand", "sky")
RANDOM_LIGHTS = ("sun", "shade", "night_flash")
RANDOM_SIZES = ((640, 480), (848, 480), (1280, 720), (1920, 1080))  # the D435 colour modes
# Tomato types: (height range, width range) in mm, cherry to beefsteak; plum is taller than wide.
TOMATO_TYPES: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "cherry": ((22.0, 32.0), (22.0, 34.0)),
    "cocktail": ((32.0, 45.0), (34.0, 48.0)),
    "round": ((45.0, 70.0), (50.0, 80.0)),
    "plum": ((55.0, 80.0), (38.0, 52.0)),
    "beefsteak": ((55.0, 75.0), (80.0, 105.0)),
}
# Flat painted things in fruit colours (a crate, a board, a tarp): NOT fruit and never in the truth.
DISTRACTOR_COLOURS: dict[str, tuple[float, float, float]] = {
    "orange": (0.90, 0.45, 0.10), "red": (0.75, 0.13, 0.08), "yellow-orange": (0.92, 0.62, 0.15),
    "rust": (0.62, 0.25, 0.10),
}
WOOD_RGB = (0.45, 0.32, 0.20)
RANDOM_FRUIT_Z_MM = (300.0, 1000.0)  # fruit centres: the default tomato profile's working range
SKY_Z_MM = 40000.0  # far beyond the depth camera's range; the depth camera sees nothing there


def _random_lighting(rng: np.random.Generator, kind: str) -> tuple[Lighting, float]:
    """(lighting, exposure): sun = strong directional, high contrast; shade = low, flat and bluish;
    night_flash = a flash beside the lens and nothing else (the background is darkened separately)."""
    if kind == "sun":
        light = _light(rng.uniform(-1.0, 1.0), rng.uniform(-1.0, -0.2), rng.uniform(-1.0, 0.3),
                       rng.uniform(0.06, 0.18), rng.uniform(0.95, 1.3), (1.0, 0.97, 0.90))
        return light, float(rng.uniform(0.9, 1.1))
    if kind == "shade":
        light = _light(rng.uniform(-0.5, 0.5), rng.uniform(-1.0, -0.5), rng.uniform(-0.8, -0.2),
                       rng.uniform(0.30, 0.45), rng.uniform(0.08, 0.2), (0.80, 0.90, 1.10))
        return light, float(rng.uniform(0.85, 1.15))
    light = _light(rng.normal(0.0, 0.04), -0.08 + rng.normal(0.0, 0.03), -1.0, 0.02, rng.uniform(0.9, 1.1),
                   (1.0, 0.98, 0.95))
    return light, 1.0


def _darkened(texture: Any, factor: float) -> Any:
    return type(texture)(texture.image * np.float32(factor), texture.origin_mm, texture.mm_per_px)


def _random_background(rng: np.random.Generator, kind: str, night: bool) -> tuple[Backdrop, dict[str, Any]]:
    """The far surface: ground seen obliquely (soil, dead leaves, sand), a bark wall, or sky beyond depth range."""
    if kind == "sky":
        texture = sky(rng, (3.2 * SKY_Z_MM, 2.4 * SKY_Z_MM), mm_per_px=100.0)
        if night:
            texture = _darkened(texture, 0.03)
        plane = dataclasses.replace(_backdrop(SKY_Z_MM, texture), depth_visible=False)  # no depth at all there
        return plane, {"background": kind, "background_z_mm": SKY_Z_MM, "tilt_deg": 0.0}
    if kind == "bark":
        z, tilt = rng.uniform(1400.0, 2500.0), math.radians(rng.uniform(-20.0, 20.0))  # nearest edge > 1.15 m
        normal = np.array([math.sin(tilt), 0.0, math.cos(tilt)])
        axis1 = np.array([math.cos(tilt), 0.0, -math.sin(tilt)])
        size = (1.3 * z / math.cos(tilt) + 600.0, 1.0 * z + 600.0)
        texture = bark(rng, size)
    else:  # the ground, tilted back so that the bottom of the image is nearer
        z, tilt = rng.uniform(1500.0, 3000.0), math.radians(rng.uniform(0.0, 40.0))
        normal, axis1 = np.array([0.0, math.sin(tilt), math.cos(tilt)]), np.array([1.0, 0.0, 0.0])
        size = (1.3 * z + 600.0, 1.2 * z / math.cos(tilt) + 600.0)
        maker = {"soil": brown_soil, "dead_leaves": dead_leaves, "sand": sand}[kind]
        texture = maker(rng, size)
    if night:  # flash fall-off: the background gets (0.7 m / its distance)^2 of the light on a fruit at 0.7 m
        texture = _darkened(texture, float(np.clip((700.0 / z) ** 2, 0.03, 0.5)))
    plane = Backdrop(np.array([0.0, 0.0, z]), normal, axis1, texture)
    return plane, {"background": kind, "background_z_mm": float(z), "tilt_deg": math.degrees(tilt)}


def _directional_radius(f: Fruit, direction: np.ndarray) -> float:
    """Distance from the centre to the surface of an upright spheroid along a unit direction."""
    a, b = f.radii
    return float(1.0 / math.sqrt((direction[0] ** 2 + direction[2] ** 2) / a**2 + direction[1] ** 2 / b**2))


def _tomato(rng: np.random.Generator, centre: np.ndarray, kind: str) -> Fruit:
    heights, widths = TOMATO_TYPES[kind]
    stage = str(rng.choice(list(plants.STAGES)))  # every ripeness stage, equally often
    return plants.make_tomato(rng, 0, centre, stage, height_mm=rng.uniform(*heights), width_mm=rng.uniform(*widths))


def _fits(rig: Rig, f: Fruit, margin: float) -> tuple[float, float, float, float] | None:
    """The fruit's box (with room for its stalk) when it lies wholly inside the image, else None."""
    x1, y1, x2, y2 = _view_box(rig, f)
    y1 -= 25.0 * rig.color.fy / f.center[2]
    w, h = rig.color.width, rig.color.height
    return (x1, y1, x2, y2) if x1 > margin and y1 > margin and x2 < w - 1 - margin and y2 < h - 1 - margin else None


def _random_fruit(rng: np.random.Generator, rig: Rig) -> tuple[list[Fruit], list[list[int]]]:
    """Single fruit apart in the image, and 0-3 clusters of 2-4 fruit touching each other (side by side, or
    one a little behind another); sizes from cherry to beefsteak, centres 300-1000 mm away."""
    margin = 0.01 * rig.color.width
    types = list(TOMATO_TYPES)
    fruit: list[Fruit] = []
    boxes: list[tuple[float, float, float, float]] = []
    groups: list[list[int]] = []
    n_clusters = int(rng.integers(1, 4)) if rng.random() < 0.7 else 0
    for _ in range(60 * n_clusters):
        if len(groups) == n_clusters:
            break
        z = rng.uniform(RANDOM_FRUIT_Z_MM[0] + 60.0, RANDOM_FRUIT_Z_MM[1])
        members = [_tomato(rng, _random_point(rng, rig, (0.15, 0.85), z), str(rng.choice(types)))]
        for _ in range(int(rng.integers(1, 4))):
            anchor = members[int(rng.integers(len(members)))]
            theta = math.radians(rng.uniform(-60.0, 60.0) + 180.0 * (rng.random() < 0.5))
            phi = math.radians(rng.uniform(-30.0, 30.0))
            direction = np.array([math.cos(theta) * math.cos(phi), math.sin(theta) * math.cos(phi), math.sin(phi)])
            probe = _tomato(rng, anchor.center, str(rng.choice(types)))
            gap = _directional_radius(anchor, direction) + _directional_radius(probe, direction) + 0.3
            candidate = dataclasses.replace(probe, center=anchor.center + gap * direction)
            others = [m for m in members if m is not anchor]
            if plants.clear_of_fruit(candidate.center, max(candidate.radii), others, gap_mm=0.5):
                members.append(candidate)
        if len(members) < 2 or min(m.center[2] - max(m.radii) for m in members) < RANDOM_FRUIT_Z_MM[0] - 20.0:
            continue
        member_boxes = [_fits(rig, m, margin) for m in members]
        if any(b is None for b in member_boxes):
            continue
        if any(_overlap(b, o, margin) for b in member_boxes for o in boxes):  # type: ignore[arg-type]
            continue
        groups.append(list(range(len(fruit), len(fruit) + len(members))))
        fruit += members
        boxes += member_boxes  # type: ignore[arg-type]
    singles = int(rng.integers(4, 11))
    for _ in range(2000):
        if len(fruit) - sum(len(g) for g in groups) == singles:
            break
        candidate = _tomato(rng, np.zeros(3), str(rng.choice(types)))
        z = rng.uniform(RANDOM_FRUIT_Z_MM[0] + max(candidate.radii), RANDOM_FRUIT_Z_MM[1])
        candidate = dataclasses.replace(candidate, center=_random_point(rng, rig, (0.0, 1.0), z))
        box = _fits(rig, candidate, margin)
        if box is None or any(_overlap(box, o, 2 * margin) for o in boxes):
            continue
        fruit.append(candidate)
        boxes.append(box)
    fruit = [dataclasses.replace(f, fruit_id=i + 1) for i, f in enumerate(fruit)]
    return fruit, [[i + 1 for i in g] for g in groups]


def _clipped_box(rig: Rig, obj: SceneObject) -> list[float] | None:
    x1, y1, x2, y2 = _view_box(rig, obj)
    w, h = rig.color.width - 1, rig.color.height - 1
    if x2 < 0 or y2 < 0 or x1 > w or y1 > h:
        return None
    return [float(np.clip(x1, 0, w)), float(np.clip(y1, 0, h)), float(np.clip(x2, 0, w)), float(np.clip(y2, 0, h))]


def _hides_fruit(rig: Rig, obj: SceneObject, nearest_mm: float, fruit: list[Fruit]) -> bool:
    """Whether `obj` overlaps a fruit in the image without being wholly behind it (it would hide or touch it)."""
    box = _view_box(rig, obj)
    return any(_overlap(box, _view_box(rig, f)) and nearest_mm < f.center[2] + max(f.radii) + 20.0 for f in fruit)


def _random_distractors(rng: np.random.Generator, rig: Rig, fruit: list[Fruit], behind_mm: float,
                        night: bool) -> tuple[list[SceneObject], list[dict[str, Any]]]:
    """1-3 fruit-coloured painted plates and 0-2 wooden posts, never in front of a fruit; and their records."""
    far = min(1800.0, behind_mm - 150.0)
    objects: list[SceneObject] = []
    records: list[dict[str, Any]] = []
    names = list(DISTRACTOR_COLOURS)
    for _ in range(int(rng.integers(1, 4))):
        for _ in range(40):
            half = (rng.uniform(40.0, 230.0), rng.uniform(30.0, 180.0))
            z = rng.uniform(450.0, far)
            rotation = _rotation_y(math.radians(rng.uniform(-30, 30))) @ _rotation_x(math.radians(rng.uniform(-30, 30)))
            normal, axis1 = rotation @ np.array([0.0, 0.0, 1.0]), rotation @ np.array([1.0, 0.0, 0.0])
            name = names[int(rng.integers(len(names)))]
            rgb = plants._jitter(rng, DISTRACTOR_COLOURS[name], 0.08)
            plate = Backdrop(_random_point(rng, rig, (0.05, 0.95), z), normal, axis1,
                             painted(rng, (2 * half[0], 2 * half[1]), rgb), half_extent_mm=half)
            corners = [plate.point + sa * half[0] * plate.axis1 + sb * half[1] * plate.axis2
                       for sa in (-1, 1) for sb in (-1, 1)]
            nearest = min(c[2] for c in corners)
            box = _clipped_box(rig, plate)
            if nearest < 350.0 or box is None or _hides_fruit(rig, plate, nearest, fruit):
                continue
            objects.append(plate)
            records.append({"kind": "painted_plate", "colour": name, "rgb": list(rgb), "z_mm": float(z),
                            "size_mm": [2 * half[0], 2 * half[1]], "box": box})
            break
    for _ in range(int(rng.integers(0, 3))):
        for _ in range(40):
            z, radius = rng.uniform(450.0, min(2500.0, behind_mm - 150.0)), rng.uniform(35.0, 75.0)
            x = (rng.uniform(0.03, 0.97) * rig.color.width - rig.color.cx) / rig.color.fx * z
            lean = rng.normal(0.0, 0.05) * z
            colour = plants._jitter(rng, WOOD_RGB, 0.15)
            post = Stem(np.array([x - lean, -1.5 * z, z]), np.array([x + lean, 1.5 * z, z]), radius, colour)
            box = _clipped_box(rig, post)
            if box is None or _hides_fruit(rig, post, z - radius, fruit):
                continue
            objects.append(post)
            records.append({"kind": "wooden_post", "colour": "wood", "rgb": list(colour), "z_mm": float(z),
                            "size_mm": [2 * radius], "box": box})
            break
    if night:  # the flash falls off with distance
        objects = [_darkened_object(o, float(np.clip((700.0 / r["z_mm"]) ** 2, 0.05, 1.0)))
                   for o, r in zip(objects, records)]
    return objects, records


def _darkened_object(obj: SceneObject, factor: float) -> SceneObject:
    if isinstance(obj, Backdrop):
        return dataclasses.replace(obj, texture=_darkened(obj.texture, factor))
    assert isinstance(obj, Stem)
    return dataclasses.replace(obj, albedo=tuple(float(c) * factor for c in obj.albedo))  # type: ignore[arg-type]


def build_random(rng: np.random.Generator, frames: int, rig: Rig, seed: int = 0) -> Scene:
    """A scene drawn at random: background, light, fruit of every stage and size, touching clusters,
    fruit-coloured distractors and a few leaves; static camera.

    The background cycles with the seed (seed mod 5) and so does the light (seed mod 3), so that any five
    consecutive seeds show every background, any three every light and any fifteen every pair; all else is
    drawn from `rng`."""
    background = RANDOM_BACKGROUNDS[seed % len(RANDOM_BACKGROUNDS)]
    light_kind = RANDOM_LIGHTS[seed % len(RANDOM_LIGHTS)]
    night = light_kind == "night_flash"
    lighting, exposure = _random_lighting(rng, light_kind)
    backdrop, info = _random_background(rng, background, night)
    fruit, clusters = _random_fruit(rng, rig)
    behind = info["background_z_mm"] * (0.7 if background != "sky" else 1.0)  # nearest the background comes
    distractors, records = _random_distractors(rng, rig, fruit, min(behind, 3000.0), night)
    with_leaves = background != "sky" or rng.random() < 0.5
    leaves = _clutter_leaves(rng, rig, fruit, int(rng.integers(0, 12))) if with_leaves else []
    objects: list[SceneObject] = [backdrop, *distractors, *fruit, *[plants.pedicel(rng, f) for f in fruit], *leaves]
    # The camera's auto white balance and exposure: partial, as real ones are (a grey-world estimate is pulled
    # by a scene's dominant colour, green leaves or blue sky, and exposure is capped), drawn last so that
    # the rest of the scene is what earlier versions drew.
    white_balance = float(rng.uniform(0.3, 0.9))
    auto_exposure = float(rng.uniform(0.3, 0.45))
    info.update(light=light_kind, resolution=[rig.color.width, rig.color.height], clusters=clusters,
                fruit_in_clusters=sum(len(c) for c in clusters), leaves=len(leaves), distractors=records,
                white_balance=round(white_balance, 3), auto_exposure=round(auto_exposure, 3))
    return Scene(objects, [Pose.identity()] * frames, lighting, exposure=exposure, info=info,
                 white_balance=white_balance, auto_exposure=auto_exposure)


SCENARIOS: dict[str, Scenario] = {
    "lab": Scenario("static camera, 7 tomatoes 300-800 mm away on a plain board, no occlusion (seed 000's lab test)",
                    30, build_lab),
    "field": Scenario("static camera, a tomato plant: fruit 300-900 mm among leaves and stems, foliage behind",
                      30, build_field),
    "row": Scenario("camera driven along a greenhouse row at 0.3-0.5 m/s, plants 0.6-0.75 m away, fruit "
                    "entering and leaving the view", 300, build_row),
    "wall": Scenario("a speckle target at 400-2000 mm and 0-30 deg tilt for depth checks; no fruit",
                     2 * len(WALL_DISTANCES_MM) * len(WALL_TILTS_DEG), build_wall, mountable=True),
    "board": Scenario("a 7x5 ChArUco board (40 mm squares) at 400-1200 mm, tilted up to 40 deg, across the view, "
                      "one pose per frame, for intrinsics and registration checks; no fruit", 24, build_board),
    "ground": Scenario("a camera mounted above flat ground (default 800 mm, pitch -15 deg), foliage far ahead, "
                       "for the mount check; no fruit", 10, build_ground, mountable=True),
    "random": Scenario("static camera, everything drawn per seed: soil, bark, dead leaves, sand or sky behind; sun, "
                       "shade or night flash; 4-22 tomatoes of every stage, cherry to beefsteak, 300-1000 mm, often "
                       "in touching clusters; fruit-coloured painted plates and wooden posts that are not fruit; "
                       "640x480 to 1920x1080", 5, build_random, sizes=RANDOM_SIZES, seeded=True),
}
