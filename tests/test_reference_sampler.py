"""The `reference` sampler: RGB-only photos ranged by a reference object of known size (issue 11).

(a) unit tests on synthetic detections (all-zero depth); (b) a rendered photo of ray-cast spheres (a
tennis ball and fruit of known sizes) surveyed end to end through the labels detector; (c) the real
photos of shared/data/images/tomatoes_with_scale, with Turkish 1 lira coins (26.15 mm) as the reference,
labelled by hand here (boxes measured on the photos).
"""

from __future__ import annotations

import csv
import math

import cv2
import numpy as np
import pytest
import yaml
from conftest import make_frame, make_intrinsics, sphere_depth_mm

from fieldsize import registry
from fieldsize.fruit_stage import FruitStage
from fieldsize.fusion_options import FusionOptions
from fieldsize.pipeline import Measuring, SurveyStats, run
from fieldsize.types import CameraIntrinsics, Detections, Flag, Frame
from fieldsize_builtin.sizers.bbox_thin_lens import BBoxThinLens
from fieldsize_builtin.sizers.surface_corrected import SurfaceCorrected
from fieldsize_builtin.trackers.none import NoTracking

BALL_MM = 65.46
INTR = make_intrinsics(1280, 960, fx=1000.0)


def sampler(**options):
    """The sampler with a tennis ball as the reference unless the options name another."""
    cls = registry.load_class("samplers", "reference").cls
    return cls(cls.Config(**{"diameter_mm": BALL_MM, **options}))


def box_of_sphere(intr: CameraIntrinsics, center_mm, diameter_mm: float) -> list[float]:
    """The pixel-edge box of a ray-cast sphere's silhouette (exact, from the hit pixels)."""
    _, hit = sphere_depth_mm(intr, np.asarray(center_mm, float), diameter_mm / 2)
    rows, cols = np.nonzero(hit)
    return [cols.min(), rows.min(), cols.max() + 1.0, rows.max() + 1.0]


def at(intr: CameraIntrinsics, u: float, v: float, z: float) -> np.ndarray:
    """The 3D point (mm) at pixel (u, v) and depth z."""
    return np.array([(u - intr.cx) / intr.fx * z, (v - intr.cy) / intr.fy * z, z])


def detections(boxes: list[list[float]], names: list[str], flags: list[int] | None = None) -> Detections:
    n = len(boxes)
    return Detections(
        np.asarray(boxes, float).reshape(-1, 4), np.ones(n), np.zeros(n, np.int64), np.array(names, dtype=object),
        flags=np.zeros(n, np.int64) if flags is None else np.asarray(flags, np.int64),
    )


def measure(s, frame: Frame, det: Detections, thin_lens: bool = False):
    """Samples and sizes: by surface-corrected (sizes from the box's angles at the centre's distance, no
    off-axis growth) or bbox-thin-lens (w = z w_px / fx)."""
    samples = s.sample(frame, det)
    sizer = BBoxThinLens(BBoxThinLens.Config()) if thin_lens else SurfaceCorrected(SurfaceCorrected.Config())
    return samples, sizer.size(frame, det, samples)


# ---------------------------------------------------------------- (a) units


def test_registered_with_described_options_and_no_depth_needed():
    cls = registry.load_class("samplers", "reference").cls
    assert cls.needs_depth is False
    for name, f in cls.Config.model_fields.items():
        assert f.description, name
    with pytest.raises(Exception, match="extra"):
        cls.Config(diameter=65)
    with pytest.raises(Exception):
        cls.Config(diameter_mm=65.46, ranging="closest")
    from fieldsize.errors import ConfigError

    with pytest.raises(ConfigError, match="diameter_mm"):  # no default size for the reference: it must be stated
        registry.load("samplers", "reference", {}, "sampler.options")


def test_a_fruit_at_the_balls_distance_is_sized_by_the_ball():
    frame = make_frame(intrinsics=INTR)  # no depth at all
    ball = box_of_sphere(INTR, at(INTR, 400, 480, 600), BALL_MM)
    fruit = box_of_sphere(INTR, at(INTR, 700, 500, 600), 70.0)
    det = detections([ball, fruit], ["sports ball", "apple"])
    samples, m = measure(sampler(), frame, det, thin_lens=True)
    assert samples.flags[0] & Flag.REFERENCE and not samples.flags[0] & Flag.RANGED_BY_REFERENCE
    assert samples.flags[1] & Flag.RANGED_BY_REFERENCE and not samples.flags[1] & Flag.REFERENCE
    assert samples.depth_mm[0] == pytest.approx(600, rel=0.02)  # the ball's centre distance, Z = f D / d_px
    assert samples.depth_mm[1] == samples.depth_mm[0]
    size = (m.width_mm[1] + m.height_mm[1]) / 2
    assert size == pytest.approx(70.0, abs=0.7)  # +-1 px of a 117 px box
    # uncertainty: 1 px on the ball's 109 px and the 5% same-distance assumption, in quadrature
    d_px = np.mean(det.wh[0])
    assert samples.depth_sigma_mm[1] == pytest.approx(samples.depth_mm[1] * math.hypot(1 / d_px, 0.05))
    assert Flag.describe(int(samples.flags[0])) == "reference"
    assert Flag.describe(int(samples.flags[1])) == "ranged_by_reference"


def test_the_focal_length_all_but_cancels_in_nearest_ranging():
    # phone photos rarely come with intrinsics: near the image centre the size is the ball's times the
    # ratio of pixel diameters whatever f is taken (off the axis the angles differ a little)
    ball, fruit = [150, 190, 260, 300], [330, 170, 450, 290]  # 110 px ball, 120 px fruit, 640x480
    det = detections([ball, fruit], ["sports ball", "orange"])
    for thin_lens in (True, False):
        sizes = []
        for fx in (800.0, 3000.0):
            intr = make_intrinsics(640, 480, fx=fx)
            _, m = measure(sampler(), make_frame(intrinsics=intr), det, thin_lens)
            sizes.append(m.width_mm[1])
        assert sizes == pytest.approx([BALL_MM * 120 / 110] * 2, rel=0.01)


def test_nearest_takes_the_nearest_ball_in_the_image_and_plane_the_plane_through_three():
    ground_z = slope_z  # a ground plane sloping away up the image, balls lying on it

    balls = [(300, 200), (900, 250), (600, 700)]
    boxes = [box_of_sphere(INTR, at(INTR, u, v, ground_z(v)), BALL_MM) for u, v in balls]
    # the plane through the balls' centres, in camera coordinates; a fruit centred on it at (640, 450)
    pts = np.array([at(INTR, u, v, ground_z(v)) for u, v in balls])
    normal = np.linalg.solve(pts, np.ones(3))
    ray = at(INTR, 640, 450, 1.0)
    z_true = 1.0 / (ray @ normal)
    fruit = box_of_sphere(INTR, ray * z_true, 75.0)
    det = detections([*boxes, fruit], ["sports ball"] * 3 + ["apple"])
    frame = make_frame(intrinsics=INTR)

    near_samples, near = measure(sampler(ranging="nearest"), frame, det)
    plane_samples, plane = measure(sampler(ranging="plane"), frame, det)
    # nearest: the ball at (600, 700), 250 px away, at ~400 mm
    assert near_samples.depth_mm[3] == pytest.approx(near_samples.depth_mm[2])
    assert plane_samples.depth_mm[3] == pytest.approx(z_true, rel=0.015)
    assert (plane.width_mm[3] + plane.height_mm[3]) / 2 == pytest.approx(75.0, rel=0.02)
    assert abs((near.width_mm[3] + near.height_mm[3]) / 2 - 75.0) > 10  # the same-distance assumption fails
    assert plane_samples.flags[3] & Flag.RANGED_BY_REFERENCE

    # two balls at two distances: nearest in the image wins; plane falls back to nearest with fewer than 3
    two = detections([boxes[0], boxes[2], box_of_sphere(INTR, at(INTR, 320, 260, 780), 70),
                      box_of_sphere(INTR, at(INTR, 620, 650, 420), 70)], ["sports ball"] * 2 + ["apple"] * 2)
    for ranging in ("nearest", "plane"):
        s, m = measure(sampler(ranging=ranging), frame, two)
        assert s.depth_mm[2] == s.depth_mm[0] and s.depth_mm[3] == s.depth_mm[1]
        assert m.width_mm[2] == pytest.approx(70 * s.depth_mm[0] / 780, rel=0.02)


def test_balls_in_a_line_do_not_make_a_plane():
    boxes = [box_of_sphere(INTR, at(INTR, u, 480, 600 + u / 10), BALL_MM) for u in (200, 600, 1000)]
    fruit = box_of_sphere(INTR, at(INTR, 600, 700, 640), 70)
    det = detections([*boxes, fruit], ["sports ball"] * 3 + ["apple"])
    s, _ = measure(sampler(ranging="plane"), make_frame(intrinsics=INTR), det)
    assert s.depth_mm[3] == s.depth_mm[1]  # nearest, the middle ball


def test_without_a_usable_reference_fruit_are_flagged_and_never_sized():
    frame = make_frame(intrinsics=INTR)
    fruit = [500, 400, 600, 500]
    cases = {
        "no ball": detections([fruit], ["apple"]),
        "ball cut by the border": detections([[0, 0, 60, 110], fruit], ["sports ball", "apple"],
                                             [int(Flag.EDGE_CUT), 0]),
        "ball too small": detections([[10, 10, 15, 15], fruit], ["sports ball", "apple"]),
    }
    for why, det in cases.items():
        s, m = measure(sampler(), frame, det)
        assert s.flags[-1] & Flag.NO_REFERENCE, why
        assert not s.flags[-1] & Flag.RANGED_BY_REFERENCE, why
        assert math.isnan(s.depth_mm[-1]) and math.isnan(m.width_mm[-1]) and math.isnan(m.height_mm[-1]), why
    far = detections([[100, 100, 210, 210], [1100, 800, 1200, 900]], ["sports ball", "apple"])
    s, _ = measure(sampler(max_reference_distance_px=300), frame, far)
    assert s.flags[1] & Flag.NO_REFERENCE and math.isnan(s.depth_mm[1])


def test_a_coin_seen_obliquely_is_ranged_by_its_larger_axis():
    # a 26.15 mm coin at 400 mm tilted 40 degrees: 65 px wide, 65 cos 40 = 50 px high
    coin, fruit = [100, 100, 165.4, 150.1], [300, 100, 480, 280]
    det = detections([coin, fruit], ["coin", "tomato"])
    intr = make_intrinsics(640, 480, fx=1000.0)
    s, m = measure(sampler(class_name="coin", diameter_mm=26.15, shape="disc"), make_frame(intrinsics=intr), det)
    assert s.depth_mm[0] == pytest.approx(1000 * 26.15 / 65.4)
    _, thin = measure(sampler(class_name="coin", diameter_mm=26.15, shape="disc"), make_frame(intrinsics=intr), det,
                      thin_lens=True)
    assert thin.width_mm[1] == pytest.approx(26.15 * 180 / 65.4)
    assert m.width_mm[1] == pytest.approx(26.15 * 180 / 65.4, rel=0.02)
    sphere, _ = measure(sampler(class_name="coin", diameter_mm=26.15), make_frame(intrinsics=intr), det)
    assert sphere.depth_mm[0] > s.depth_mm[0] * 1.1  # the mean of the axes puts it too far


def test_fruit_resting_beside_coins_on_a_table_seen_from_above():
    # coins lying flat on a table 400 mm below the camera, a 70 mm tomato on it: its centre at 365 mm
    coin_px = 1000 * 26.15 / 400
    coins = [[u - coin_px / 2, 480 - coin_px / 2, u + coin_px / 2, 480 + coin_px / 2] for u in (300, 1000)]
    tomato = box_of_sphere(INTR, at(INTR, 640, 300, 365), 70.0)
    det = detections([*coins, tomato], ["coin", "coin", "tomato"])
    options = dict(class_name="coin", diameter_mm=26.15, shape="disc")
    frame = make_frame(intrinsics=INTR)
    s, m = measure(sampler(**options, resting=True), frame, det)
    assert s.depth_mm[0] == pytest.approx(400) and s.depth_mm[2] == pytest.approx(365, abs=2)
    assert m.width_mm[2] == pytest.approx(70, abs=0.7)
    _, flat = measure(sampler(**options), frame, det)  # at the coins' distance: 400 / 365 too large
    assert flat.width_mm[2] == pytest.approx(70 * 400 / 365, abs=1.0)
    # on a sloping table with three coins, `plane` lifts the fruit off the coins' plane the same way
    normal = np.array([0.0, -0.3, 1.0]) / np.linalg.norm([0.0, -0.3, 1.0])  # tilted about x
    d0 = 420.0

    def on_table(u, v, lift=0.0):
        ray = at(INTR, u, v, 1.0)
        return ray * (d0 - lift) / (ray @ normal)

    coins3 = []
    for u, v in ((250, 700), (1000, 650), (640, 150)):
        c = on_table(u, v)
        px = 1000 * 26.15 / c[2]  # facing-the-camera size at its depth (the tilt foreshortens the other axis)
        coins3.append([u - px / 2, v - px / 2, u + px / 2, v + px / 2])
    # a tomato of 70 mm whose centre is 35 mm off the table: at n . P = d0 - 35
    ray = at(INTR, 640, 420, 1.0)
    center = ray / np.linalg.norm(ray)
    rho = (d0 - 35.0) / (center @ normal)
    tomato3 = box_of_sphere(INTR, center * rho, 70.0)
    det3 = detections([*coins3, tomato3], ["coin"] * 3 + ["tomato"])
    s3, m3 = measure(sampler(**options, ranging="plane", resting=True), frame, det3)
    assert (m3.width_mm[3] + m3.height_mm[3]) / 2 == pytest.approx(70, rel=0.02)


def test_a_mask_gives_the_equivalent_circle_diameter():
    intr = make_intrinsics(320, 240, fx=500.0)
    yy, xx = np.mgrid[0:240, 0:320]
    ball = (xx - 80) ** 2 + (yy - 120) ** 2 <= 40**2  # 80 px across
    # a box 20% too large (a loose detector box) does not matter with the mask
    det = Detections([[32, 72, 128, 168], [180, 80, 260, 160]], np.ones(2), np.zeros(2, np.int64),
                     np.array(["sports ball", "apple"], dtype=object), mask=np.stack([ball, np.zeros_like(ball)]))
    s = sampler().sample(make_frame(intrinsics=intr), det)
    assert s.depth_mm[0] == pytest.approx(500 * BALL_MM / 80, rel=0.015)


def test_references_stay_in_the_detections_but_never_reach_the_fruit_table_or_the_summary():
    frames = []
    for k in range(3):
        frames.append(make_frame(intrinsics=INTR, index=k))
    ball = box_of_sphere(INTR, at(INTR, 300, 480, 600), BALL_MM)
    fruits = [box_of_sphere(INTR, at(INTR, 700, 300, 600), 70.0), box_of_sphere(INTR, at(INTR, 900, 700, 600), 80.0)]

    class Fixed:
        def detect(self, frame):
            if frame.index == 2:  # a photo without the ball
                return detections(fruits, ["apple", "apple"])
            return detections([ball, *fruits], ["sports ball", "apple", "apple"])

    measuring = Measuring(Fixed(), sampler(), SurfaceCorrected(SurfaceCorrected.Config()))
    stage = FruitStage(NoTracking(NoTracking.Config()), FusionOptions(min_sightings=1))
    seen = []

    class Keep:
        def write(self, result):
            seen.append(result)

    stats = run(frames, measuring, [Keep()], stage, stats=SurveyStats())
    table = stage.finish()
    assert stats.detections == 8 and stats.references == 2
    assert stats.sized == 4  # two fruit in each of the two photos with the ball; none in the third
    assert sorted(round(w) for w in stats.widths_mm) == [70, 70, 80, 80]
    flags = np.concatenate([r.flags for r in seen])
    assert ((flags & int(Flag.REFERENCE)) != 0).sum() == 2  # still in the detections (detections.csv)
    assert ((flags & int(Flag.NO_REFERENCE)) != 0).sum() == 2
    assert len(table.fruits) == 6 and {f.class_name for f in table.fruits} == {"apple"}
    sized = [f for f in table.fruits if f.sized]
    assert len(sized) == 4
    for f in sized:  # the 95% interval carries the reference's uncertainty (~5%), not a stereo camera's
        assert 0.09 * f.width_mm < f.width_ci95_mm < 0.13 * f.width_mm
    assert [f.flags for f in table.fruits if not f.sized] == [("no_reference",)] * 2


# ---------------------------------------------------------------- (b) a rendered photo, end to end


def render(intr: CameraIntrinsics, spheres: list[tuple[np.ndarray, float, tuple[int, int, int]]],
           rng: np.random.Generator) -> tuple[np.ndarray, list[tuple[list[float], int]]]:
    """A textured grey backdrop with ray-cast spheres (nearest wins), shaded; and each sphere's visible box."""
    h, w = intr.height, intr.width
    image = (110 + rng.normal(0, 12, (h, w, 3))).clip(0, 255)
    image = cv2.GaussianBlur(image, (0, 0), 2)
    zbuf = np.full((h, w), np.inf)
    owner = np.full((h, w), -1)
    for k, (center, diameter, _) in enumerate(spheres):
        z, hit = sphere_depth_mm(intr, center, diameter / 2)
        nearer = hit & (z < zbuf)
        zbuf[nearer], owner[nearer] = z[nearer], k
    boxes = []
    for k, (center, diameter, rgb) in enumerate(spheres):
        mine = owner == k
        rows, cols = np.nonzero(mine)
        shade = 0.6 + 0.4 * np.clip(1 - (zbuf[mine] - zbuf[mine].min()) / (diameter / 2), 0, 1)
        texture = rng.normal(1, 0.05, rows.size)
        image[mine] = np.outer(shade * texture, rgb).clip(0, 255)
        boxes.append([cols.min(), rows.min(), cols.max() + 1.0, rows.max() + 1.0])
    return image.astype(np.uint8), boxes


def segment_boxes(image: np.ndarray, rgb: tuple[int, int, int]) -> list[list[float]]:
    """A stand-in detector: connected regions of about that hue (what a labelling tool would box)."""
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
    hue = cv2.cvtColor(np.uint8([[rgb]]), cv2.COLOR_RGB2HSV)[0, 0, 0]
    diff = np.abs(hsv[..., 0].astype(int) - int(hue))
    keep = (np.minimum(diff, 180 - diff) < 6) & (hsv[..., 1] > 120)
    n, _, stats, _ = cv2.connectedComponentsWithStats(keep.astype(np.uint8))
    return [[float(x), float(y), float(x + bw), float(y + bh)] for x, y, bw, bh, a in stats[1:] if a > 200]


SCENES = {
    # one ball beside the fruit, all centred 600 mm away (the same-distance assumption holds)
    "same_distance": [((300, 480, 600), BALL_MM, "ball"), ((650, 300, 600), 62.0, "fruit"),
                      ((900, 520, 600), 74.0, "fruit"), ((620, 700, 600), 81.0, "fruit")],
    # three balls on a ground sloping away (rows 180-760 at 856-465 mm) and fruit centred on that plane
    "slope": [((250, 760, None), BALL_MM, "ball"), ((1050, 720, None), BALL_MM, "ball"),
              ((640, 180, None), BALL_MM, "ball"), ((420, 420, None), 68.0, "fruit"),
              ((860, 380, None), 77.0, "fruit"), ((640, 600, None), 58.0, "fruit")],
}
BALL_RGB, FRUIT_RGB = (200, 230, 40), (210, 40, 30)


def slope_z(v: float) -> float:
    """The depth at image row v of the plane z = 600 - y (mm, y down): 856 mm at row 180, 454 mm at row 800."""
    return 600.0 / (1.0 + (v - INTR.cy) / INTR.fy)


def scene_spheres(name: str) -> list[tuple[np.ndarray, float, tuple[int, int, int]]]:
    out = []
    for (u, v, z), diameter, kind in SCENES[name]:
        z = slope_z(v) if z is None else z
        out.append((at(INTR, u, v, z), diameter, BALL_RGB if kind == "ball" else FRUIT_RGB))
    return out


@pytest.mark.parametrize("ranging", ["nearest", "plane"])
@pytest.mark.parametrize("sizer", ["bbox-thin-lens", "surface-corrected"])
def test_a_rendered_photo_surveyed_end_to_end(tmp_path, ranging, sizer):
    from fieldsize.sinks import read_detections_csv
    from fieldsize.sinks.fruits_csv import read_fruits_csv
    from fieldsize.survey import survey

    rng = np.random.default_rng(11)
    photos = tmp_path / "photos"
    photos.mkdir()
    (photos / "camera.yaml").write_text(yaml.safe_dump({"color": INTR.to_dict()}))
    labels = tmp_path / "labels.csv"
    truth = {}
    with open(labels, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["image", "x", "y", "w", "h", "class_name"])
        for name in SCENES:
            spheres = scene_spheres(name)
            image, _ = render(INTR, spheres, rng)
            cv2.imwrite(str(photos / f"{name}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
            for rgb, cls in ((BALL_RGB, "sports ball"), (FRUIT_RGB, "apple")):
                for x1, y1, x2, y2 in segment_boxes(image, rgb):
                    out.writerow([f"{name}.png", x1, y1, x2 - x1, y2 - y1, cls])
            for center, diameter, rgb in spheres:
                if rgb == FRUIT_RGB:
                    px = center[:2] / center[2] * INTR.fx + [INTR.cx, INTR.cy]
                    truth[(name, round(px[0]), round(px[1]))] = diameter
    profile = tmp_path / "photo.yaml"
    profile.write_text(yaml.safe_dump({
        "name": "photo",
        "detector": {"name": "labels", "options": {"path": str(labels)}},
        "sampler": {"name": "reference", "options": {"class_name": "sports ball", "diameter_mm": BALL_MM,
                                                      "ranging": ranging}},
        "sizer": {"name": sizer},
        "tracker": {"name": "none"},
        "fusion": {"min_sightings": 1},
        "recording": {"rerun": False},
    }))
    stats, outputs = survey(str(photos), str(profile), tmp_path / "run", rerun=False)
    rows = read_detections_csv(outputs.detections_csv)
    assert sum("reference" in r["flags"].split("|") for r in rows) == 4  # every ball, kept in detections.csv
    fruits = read_fruits_csv(outputs.fruits_csv)
    assert len(fruits) == 6 and all(f.class_name == "apple" for f in fruits)
    assert stats.references == 4 and stats.sized == 6
    # the export counts the fruit only, from fruits.csv or (a run without one) from detections.csv
    from fieldsize.export.runs import read_runs

    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / "detections.csv").write_bytes(outputs.detections_csv.read_bytes())
    for run_dir in (tmp_path / "run", bare):
        (run,) = read_runs([run_dir])
        assert len(run.fruits) == 6 and {f.class_name for f in run.fruits} == {"apple"}, run_dir
    errors = {}
    for r in rows:
        if r["class_name"] != "apple":
            continue
        scene = ["same_distance", "slope"][r["frame"]]
        cu, cv = (r["x1"] + r["x2"]) / 2 - 0.5, (r["y1"] + r["y2"]) / 2 - 0.5
        key = min((k for k in truth if k[0] == scene), key=lambda k: math.hypot(k[1] - cu, k[2] - cv))
        errors.setdefault(scene, []).append((r["width_mm"] + r["height_mm"]) / 2 - truth[key])
    for scene, e in errors.items():
        rmse = np.sqrt(np.mean(np.square(e)))
        print(f"{ranging} {sizer} {scene}: size errors (mm) {np.round(e, 2).tolist()}, RMSE {rmse:.2f}")
    # bbox-thin-lens grows off the axis (w = z w_px / fx; 1-5% at 10-25 degrees); surface-corrected does not
    limit = 2.0 if sizer == "bbox-thin-lens" else 0.5
    assert np.sqrt(np.mean(np.square(errors["same_distance"]))) < limit
    if ranging == "plane":
        assert np.sqrt(np.mean(np.square(errors["slope"]))) < limit
    else:  # fruit at other distances than their nearest ball: the same-distance assumption's error
        assert np.sqrt(np.mean(np.square(errors["slope"]))) > 3.0


# ---------------------------------------------------------------- (c) real photos: tomatoes and coins

COIN_MM = 26.15  # the bimetallic Turkish 1 lira coin (2009-) seen in test1, test3 and test4
# boxes measured on the photos as cv2 reads them (EXIF orientation applied): x1 y1 x2 y2, pixels
PHOTO_LABELS = {
    "test1": {"coin": [(746, 545, 907, 710)], "tomato": [(349, 204, 783, 639)]},
    "test3": {"coin": [(260, 940, 453, 1124), (531, 921, 722, 1105)], "tomato": [(361, 324, 864, 796)]},
    "test4": {"coin": [(454, 1298, 647, 1492), (749, 1272, 941, 1464)],
              "tomato": [(308, 743, 749, 1198), (648, 405, 1144, 885)]},
    "test": {"tomato": [(125, 774, 681, 1289)]},  # no coin: the tomato gets no size
}


def test_tomatoes_on_a_desk_sized_by_coins(shared_data, tmp_path):
    from fieldsize_builtin.detectors.labels import LabelsDetector

    folder = shared_data / "images" / "tomatoes_with_scale"
    if not folder.is_dir():
        pytest.skip(f"{folder} not found (see shared/data/PROVENANCE.md)")
    frames = []
    for k, stem in enumerate(PHOTO_LABELS):
        bgr = cv2.imread(str(folder / f"{stem}.jpg"))
        h, w = bgr.shape[:2]
        # a guess for a phone main camera (about 26 mm equivalent): fx 0.8 of the long side; nearest ranging
        # hardly depends on it, `resting` does (through the distance it gives)
        intr = make_intrinsics(w, h, fx=0.8 * max(w, h))
        frames.append(Frame(k, float(k), cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), np.zeros((h, w), np.uint16), 0.001,
                            intr, name=stem))
    det_rows = [["image", "x", "y", "w", "h", "class_name"]]
    for stem, classes in PHOTO_LABELS.items():
        for cls, boxes in classes.items():
            det_rows += [[f"{stem}.jpg", x1, y1, x2 - x1, y2 - y1, cls] for x1, y1, x2, y2 in boxes]
    with open(tmp_path / "labels.csv", "w", newline="") as f:
        csv.writer(f).writerows(det_rows)
    detector = LabelsDetector(LabelsDetector.Config(path=str(tmp_path / "labels.csv")))
    for resting in (False, True):  # at the coins' distance, or standing a radius off the desk they lie on
        measuring = Measuring(detector, sampler(class_name="coin", diameter_mm=COIN_MM, shape="disc", resting=resting),
                              SurfaceCorrected(SurfaceCorrected.Config()))
        results = []

        class Keep:
            def write(self, result):
                results.append(result)

        stats = run(frames, measuring, [Keep()], stats=SurveyStats())
        measured = {}
        for r in results:
            for i in range(len(r)):
                if r.detections.class_name[i] != "tomato":
                    continue
                m = r.measurements
                measured.setdefault(r.frame.name, []).append(
                    (round(float(m.width_mm[i]), 1), round(float(m.height_mm[i]), 1), Flag.describe(int(r.flags[i]))))
        for stem, values in measured.items():
            print(f"resting={resting} {stem}: tomato width, height (mm), flags: {values}")
        assert stats.references == 5
        for stem in ("test1", "test3", "test4"):
            for width, height, flags in measured[stem]:
                assert flags == "ranged_by_reference"
                assert 40 <= width <= 100 and 40 <= height <= 100, (stem, width, height)
        (width, height, flags), = measured["test"]
        assert flags == "no_reference" and math.isnan(width) and math.isnan(height)


def test_the_shipped_profile_detects_fruit_and_balls_and_ranges_by_the_ball(shared_data):
    from fieldsize import profile as profiles

    prof, _ = profiles.load("fruit-photo-reference")
    assert prof.sampler.name == "reference" and prof.tracker is not None and prof.tracker.name == "none"
    detector, sampler_, _ = profiles.build_plugins(prof)
    assert "sports ball" in detector.config.classes and "apple" in detector.config.classes
    assert sampler_.config.class_name == "sports ball" and sampler_.config.diameter_mm == BALL_MM
    assert sampler_.needs_depth is False
