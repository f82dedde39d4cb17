"""The scenes: a controlled lab, a plant in the field, a camera driven along a row, and the calibration
targets: a depth wall, a ChArUco board, the ground under a mounted camera.

Each builder takes a random generator, the frame count and the rig (and, where `Scenario.mountable`, a
`MountPose` keyword) and returns a `Scene`: static world objects (mm; x right, y down, z away from the camera
at the start) and the colour camera's pose per frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fieldsize.synth import plants
from fieldsize.synth.mount import MOUNT_TO_SCENE, MountPose
from fieldsize.synth.objects import Backdrop, Fruit, SceneObject
from fieldsize.synth.rig import Pose, Rig
from fieldsize.synth.shading import Lighting
from fieldsize.synth.texture import charuco_plate, foliage, plain_board, soil, speckle_target

FPS = 30


@dataclass(frozen=True, eq=False)
class Scene:
    objects: list[SceneObject]
    poses: list[Pose]
    lighting: Lighting
    exposure: float = 1.0
    motion_blur_px: float = 0.0  # horizontal smear of the colour image (the colour camera's exposure)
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


def build_wall(rng: np.random.Generator, frames: int, rig: Rig, mount: MountPose | None = None) -> Scene:
    """A speckle target filling the view at each distance (on the optical axis) and tilt about the vertical.

    Poses run tilt by tilt, each through all distances; with fewer frames than poses the first ones are used,
    with more each pose is held for several frames (new noise each frame). With a mount the camera is also
    pitched and rolled and stands `height_mm` above flat ground (seen below the wall where it is near enough);
    the plane's tilt_deg is then the angle between its normal and the optical axis.
    """
    target = Backdrop(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]),
                      speckle_target(rng, (2400.0, 2400.0)))
    objects: list[SceneObject] = [target]
    level = np.eye(3)
    if mount is not None:
        objects.append(_ground(rng, mount.height_mm))
        level = mount.scene_rotation()
    settings = [(d, t) for t in WALL_TILTS_DEG for d in WALL_DISTANCES_MM]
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
    return Scene(objects, poses, _light(0.0, -0.3, -1.0, 0.4, 0.6), exposure=1.0, frame_info=info, mount=mount)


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
}
