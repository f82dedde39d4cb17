"""The scene generator: real .db3 output, geometric truth, and the D435-like depth model's physics."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from fieldsize.errors import ConfigError
from fieldsize.synth import SCENARIOS, DepthModel, generate, load_truth
from fieldsize.synth import depth_model as dm
from fieldsize.synth.rig import d435_rig

GLASS = 4.2
BASELINE = 50.0


def _play(path: Path) -> dict:
    """Every raw frame of a recording through pyrealsense2 playback, in frame-number order, with calibration.

    The file's device is paused in non-real-time mode before its sensors start, so no frame is skipped.
    """
    import pyrealsense2 as rs

    device = rs.context().load_device(str(path))
    playback = device.as_playback()
    playback.set_real_time(False)
    playback.pause()
    sensors = device.query_sensors()
    profiles = {p.stream_type(): p.as_video_stream_profile() for s in sensors for p in s.get_stream_profiles()}
    syncer = rs.syncer()
    for sensor in sensors:
        sensor.open(sensor.get_stream_profiles())
        sensor.start(syncer)
    playback.resume()
    frames: dict[str, dict[int, np.ndarray]] = {"color": {}, "depth": {}}
    idle = 0
    while idle < 3:
        ok, frameset = syncer.try_wait_for_frames(200)
        if not ok:
            idle += playback.current_status() == rs.playback_status.stopped
            continue
        for f in frameset:
            kind = "depth" if f.get_profile().stream_type() == rs.stream.depth else "color"
            frames[kind][f.get_frame_number()] = np.asanyarray(f.get_data()).copy()
    for sensor in sensors:
        sensor.stop()
        sensor.close()
    ext = profiles[rs.stream.depth].get_extrinsics_to(profiles[rs.stream.color])
    return {
        "color": [frames["color"][k] for k in sorted(frames["color"])],
        "depth": [frames["depth"][k] for k in sorted(frames["depth"])],
        "color_intrinsics": profiles[rs.stream.color].get_intrinsics(),
        "depth_intrinsics": profiles[rs.stream.depth].get_intrinsics(),
        "rotation": np.array(ext.rotation).reshape(3, 3).T,  # librealsense stores it column-major
        "translation": np.array(ext.translation),
        "depth_units": device.first_depth_sensor().get_option(rs.option.depth_units),
    }


def _ray_hit_z(center: np.ndarray, width: float, height: float, ray: np.ndarray) -> float:
    """z where the ray (x, y, 1) from the origin first meets an upright spheroid."""
    m = np.diag([4 / width**2, 4 / height**2, 4 / width**2])
    a, b, c = ray @ m @ ray, ray @ m @ center, center @ m @ center - 1.0
    return float((b - np.sqrt(b * b - a * c)) / a)


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("lab") / "lab.db3"
    return generate("lab", out, frames=3, seed=3)


def test_unknown_scenario_lists_the_scenarios(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as err:
        generate("orchard-on-mars", tmp_path / "x.db3")
    for name in ("lab", "field", "row", "wall"):
        assert name in str(err.value)


def test_output_must_be_db3(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="db3"):
        generate("lab", tmp_path / "x.bag", frames=1)


@pytest.mark.slow
def test_same_seed_gives_same_truth_bytes_and_pixels(tmp_path: Path) -> None:
    a = generate("field", tmp_path / "a.db3", frames=2, seed=5, width=320, height=240)
    b = generate("field", tmp_path / "b.db3", frames=2, seed=5, width=320, height=240)
    c = generate("field", tmp_path / "c.db3", frames=2, seed=6, width=320, height=240)
    assert a.truth.read_bytes() == b.truth.read_bytes()
    assert a.truth.read_bytes() != c.truth.read_bytes()
    pa, pb = _play(a.recording), _play(b.recording)
    for key in ("color", "depth"):
        assert len(pa[key]) == len(pb[key]) == 2
        for x, y in zip(pa[key], pb[key], strict=True):
            np.testing.assert_array_equal(x, y)
    # New sensor noise every frame of a static scene.
    assert np.count_nonzero(pa["depth"][0] != pa["depth"][1]) > 1000


def test_recording_plays_back_with_both_streams_calibration(lab) -> None:
    played = _play(lab.recording)
    rig = d435_rig()
    assert len(played["color"]) == len(played["depth"]) == lab.frames == 3
    for got, want in ((played["color_intrinsics"], rig.color), (played["depth_intrinsics"], rig.depth)):
        assert (got.width, got.height) == (want.width, want.height)
        assert got.fx == pytest.approx(want.fx, abs=1e-3) and got.fy == pytest.approx(want.fy, abs=1e-3)
        assert got.ppx == pytest.approx(want.cx, abs=1e-3) and got.ppy == pytest.approx(want.cy, abs=1e-3)
    assert played["color_intrinsics"].fx == pytest.approx(615, abs=5)
    assert played["depth_intrinsics"].fx == pytest.approx(385, abs=5)
    np.testing.assert_allclose(played["rotation"], rig.depth_to_color.rotation, atol=1e-6)
    np.testing.assert_allclose(played["translation"], rig.depth_to_color.translation, atol=1e-7)
    assert played["translation"][0] == pytest.approx(0.015, abs=0.001)
    assert played["depth_units"] == pytest.approx(0.001)
    assert played["color"][0].shape == (480, 640, 3) and played["depth"][0].dtype == np.uint16
    scene = json.loads(lab.scene.read_text())
    assert scene["depth_intrinsics"]["fx"] == pytest.approx(rig.depth.fx)
    assert scene["depth_to_color"]["translation"] == pytest.approx(list(rig.depth_to_color.translation))
    assert scene["depth_model"]["front_glass_offset_mm"] == GLASS
    assert len(scene["per_frame"]) == 3


def test_lab_truth_is_seven_whole_tomatoes_inside_their_boxes(lab) -> None:
    truth = load_truth(lab.truth)
    assert lab.fruit == 7 and len(truth) == 7 * lab.frames
    first = truth[truth["frame"] == 0]
    assert np.all((first["z_mm"] >= 300) & (first["z_mm"] <= 800))
    assert np.all((first["height_mm"] >= 45) & (first["height_mm"] <= 70))
    assert np.all((first["width_mm"] >= 50) & (first["width_mm"] <= 80))
    assert np.all(first["visible_fraction"] > 0.98)
    assert set(first["ripeness"]) <= {"ripe", "half_ripe", "breaker"}
    # What each whole fruit shows of its skin and blush colours fills about its ellipse (the sepals apart).
    shown = first["skin_px"] + first["blush_px"]
    ellipse = np.pi / 4 * (first["x2"] - first["x1"]) * (first["y2"] - first["y1"])
    assert np.all((shown > 0.8 * ellipse) & (shown <= 1.05 * ellipse))
    assert np.any(first["blush_px"] > 0) and np.any(first["skin_px"] > 0)
    intr = d435_rig().color
    u = intr.fx * first["x_mm"] / first["z_mm"] + intr.cx
    v = intr.fy * first["y_mm"] / first["z_mm"] + intr.cy
    assert np.all((first["x1"] < u) & (u < first["x2"]) & (first["y1"] < v) & (v < first["y2"]))
    # The box is the silhouette: its width is about f * width / z (exact for a sphere on the axis).
    box_w_mm = (first["x2"] - first["x1"]) * first["z_mm"] / intr.fx
    np.testing.assert_allclose(box_w_mm, first["width_mm"], rtol=0.1)


def test_lab_depth_at_fruit_centre_is_the_front_surface_less_the_glass_offset(lab) -> None:
    from fieldsize.sources.realsense import RecordingSource

    with RecordingSource(lab.recording) as source:  # depth aligned to colour by rs.align
        aligned = [frame.depth for frame in source]
    assert len(aligned) == lab.frames
    truth = load_truth(lab.truth)
    intr = d435_rig().color
    fx_depth = d435_rig().depth.fx
    for row in truth[truth["frame"] == 0]:
        centre = np.array([row["x_mm"], row["y_mm"], row["z_mm"]])
        u = intr.fx * centre[0] / centre[2] + intr.cx
        v = intr.fy * centre[1] / centre[2] + intr.cy
        ray = np.array([(round(u) - intr.cx) / intr.fx, (round(v) - intr.cy) / intr.fy, 1.0])
        expected = _ray_hit_z(centre, row["width_mm"], row["height_mm"], ray) - GLASS
        # On the optical axis this is z_centre - width/2 - 4.2 exactly.
        assert expected <= row["z_mm"] - row["width_mm"] / 2 - GLASS + 8.0
        window = aligned[0][round(v) - 1 : round(v) + 2, round(u) - 1 : round(u) + 2].astype(float)
        measured = np.median(window[window > 0])
        sigma = expected**2 * 0.08 / (fx_depth * BASELINE)
        assert abs(measured - expected) < 3 * sigma + 1.5, (row["fruit_id"], measured, expected)


@pytest.mark.slow
@pytest.mark.parametrize("frame", [1, 5])  # tilt 0 at 600 and 1500 mm
def test_wall_noise_matches_the_stereo_model(tmp_path: Path, frame: int) -> None:
    result = generate("wall", tmp_path / "wall.db3", frames=7, seed=2)
    assert result.fruit == 0 and len(load_truth(result.truth)) == 0
    plane = json.loads(result.scene.read_text())["per_frame"][frame]["plane"]
    assert plane["tilt_deg"] == 0.0
    depth = _play(result.recording)["depth"][frame].astype(float)
    fx = d435_rig().depth.fx
    h, w = depth.shape
    patch = depth[h // 2 - 60 : h // 2 + 60, w // 2 - 60 : w // 2 + 60]
    rows, cols = np.mgrid[0:120, 0:120]
    ok = patch > 0
    design = np.stack([cols[ok], rows[ok], np.ones(ok.sum())], axis=1)
    coef, *_ = np.linalg.lstsq(design, patch[ok], rcond=None)
    residual_std = float(np.std(patch[ok] - design @ coef))
    z = plane["z_on_axis_mm"]
    predicted = z**2 * 0.08 / (fx * BASELINE)
    assert residual_std == pytest.approx(predicted, rel=0.25)
    assert np.median(patch[ok]) == pytest.approx(z - GLASS, abs=max(2.0, predicted))


def test_wall_scene_lists_the_plane_per_frame(tmp_path: Path) -> None:
    result = generate("wall", tmp_path / "wall.db3", frames=21, seed=0, width=160, height=120)
    frames = json.loads(result.scene.read_text())["per_frame"]
    distances = sorted({round(f["plane"]["z_on_axis_mm"]) for f in frames})
    tilts = sorted({f["plane"]["tilt_deg"] for f in frames})
    assert distances[0] == 400 and distances[-1] == 2000 and tilts == [0.0, 15.0, 30.0]
    tilted = next(f["plane"] for f in frames if f["plane"]["tilt_deg"] == 30.0)
    normal = np.array(tilted["normal"])
    assert np.degrees(np.arccos(normal[2])) == pytest.approx(30.0, abs=1e-6)
    assert tilted["distance_mm"] == pytest.approx(tilted["z_on_axis_mm"] * normal[2])


def test_shadow_band_lies_left_of_a_near_fruit_and_has_the_stereo_width(tmp_path: Path) -> None:
    model = dataclasses.replace(DepthModel.ideal(), stereo_shadow=True)
    result = generate("lab", tmp_path / "lab.db3", frames=1, seed=1, depth_model=model)
    depth = _play(result.recording)["depth"][0]
    scene = json.loads(result.scene.read_text())
    wall_z = scene["scene"]["wall_z_mm"]
    rig = d435_rig()
    d = rig.depth
    back = rig.depth_to_color.inverse()
    checked = 0
    for row in load_truth(result.truth):
        centre = back.apply(np.array([[row["x_mm"], row["y_mm"], row["z_mm"]]]) / 1000.0)[0] * 1000.0
        u = int(round(d.fx * centre[0] / centre[2] + d.cx))
        v = int(round(d.fy * centre[1] / centre[2] + d.cy))
        line = depth[v].astype(float)
        radius = row["width_mm"] / 2
        on_fruit = np.flatnonzero(np.abs(line - centre[2]) < radius + 3)
        on_fruit = on_fruit[np.abs(on_fruit - u) < d.fx * 2 * radius / centre[2]]
        left_edge, right_edge = on_fruit.min(), on_fruit.max()
        expected = d.fx * BASELINE * (1.0 / centre[2] - 1.0 / wall_z)
        beyond = left_edge - int(round(expected)) - 3
        whole = abs(right_edge - left_edge + 1 - d.fx * 2 * radius / centre[2]) <= 2
        if abs(line[beyond] - wall_z) > 20 or not whole:  # another fruit is in the way: its band or ours
            continue
        holes_left = 0
        while line[left_edge - 1 - holes_left] == 0:
            holes_left += 1
        assert holes_left == pytest.approx(expected, abs=2.0), (row["fruit_id"], holes_left, expected)
        assert line[right_edge + 1] > 0 and line[right_edge + 2] > 0, row["fruit_id"]
        checked += 1
    assert checked >= 3, checked


@pytest.mark.slow
def test_field_has_partly_hidden_fruit_among_leaves(tmp_path: Path) -> None:
    result = generate("field", tmp_path / "field.db3", frames=1, seed=0)
    truth = load_truth(result.truth)
    assert 8 <= len(truth) <= 12
    assert np.all((truth["z_mm"] >= 300) & (truth["z_mm"] <= 900))
    partly = (truth["visible_fraction"] >= 0.4) & (truth["visible_fraction"] <= 0.9)
    assert partly.sum() >= 2
    assert np.all((truth["visible_fraction"] >= 0) & (truth["visible_fraction"] <= 1))
    assert len(set(truth["ripeness"])) >= 2
    intr = d435_rig().color
    u = intr.fx * truth["x_mm"] / truth["z_mm"] + intr.cx
    v = intr.fy * truth["y_mm"] / truth["z_mm"] + intr.cy
    assert np.all((truth["x1"] <= u) & (u <= truth["x2"]) & (truth["y1"] <= v) & (v <= truth["y2"]))


@pytest.mark.slow
def test_row_camera_moves_and_fruit_keep_their_ids(tmp_path: Path) -> None:
    result = generate("row", tmp_path / "row.db3", frames=12, seed=4, width=320, height=240)
    truth = load_truth(result.truth)
    speed = json.loads(result.scene.read_text())["scene"]["speed_mm_s"]
    assert 300 <= speed <= 500
    tracked = 0
    for fruit_id in np.unique(truth["fruit_id"]):
        mine = truth[truth["fruit_id"] == fruit_id]
        mine = mine[np.argsort(mine["frame"])]
        if len(mine) < 5:
            continue
        tracked += 1
        steps = np.diff(mine["x_mm"]) / np.diff(mine["frame"])
        # The camera drives along +x, so fruit slide towards -x, by about the distance driven per frame.
        np.testing.assert_allclose(steps, -speed / 30, rtol=0.25)
        assert np.ptp(mine["height_mm"]) == 0 and np.ptp(mine["width_mm"]) == 0
    assert tracked >= 2


def test_default_row_holds_enough_fruit() -> None:
    rig = d435_rig()
    spec = SCENARIOS["row"]
    assert spec.default_frames == 300
    scene = spec.build(np.random.default_rng([0, 0]), spec.default_frames, rig)
    path_end = scene.poses[-1].position_mm[0]
    along_path = [f for f in scene.fruit if -200 < f.center[0] < path_end + 200]
    assert 20 <= len(along_path) <= 80


# The depth model's effects, each on its own.

FX = 385.0


def test_ideal_model_reports_true_depth_in_whole_mm() -> None:
    z = np.full((60, 80), 812.4)
    model = DepthModel.ideal()
    prep = dm.prepare(model, z, np.zeros(z.shape, np.int32), {}, np.zeros(z.shape, np.float32), FX)
    out = dm.measure(model, prep, FX, 0.001, np.random.default_rng(0))
    assert out.dtype == np.uint16 and np.all(out == 812)


def test_glass_offset_and_range_limits() -> None:
    z = np.array([[500.0, 250.0, 11000.0, np.inf]])
    out = dm.to_depth_units(z, np.zeros(z.shape, bool), GLASS, 280.0, 10000.0, 0.001)
    assert out.tolist() == [[496, 0, 0, 0]]


def test_stereo_shadow_is_left_of_a_step_with_the_disparity_difference_width() -> None:
    z = np.full((20, 640), 1500.0)
    z[:, 300:400] = 500.0
    shadow = dm.stereo_shadow(z, FX, BASELINE)
    expected = FX * BASELINE * (1 / 500.0 - 1 / 1500.0)  # 25.7 px
    cols = np.flatnonzero(shadow[10])
    assert cols.max() == 299 and len(cols) == pytest.approx(expected, abs=1.0)
    assert not shadow[:, 400:].any() and not shadow[:, 300:400].any()


def test_left_band_is_the_disparity_wide() -> None:
    z = np.full((10, 640), 1000.0)
    band = dm.left_band(z, FX, BASELINE)
    assert np.flatnonzero(band[0]).max() + 1 == pytest.approx(FX * BASELINE / 1000.0, abs=1.0)


@pytest.mark.parametrize("z_mm", [500.0, 2000.0])
def test_correlated_noise_has_the_stereo_rms(z_mm: float) -> None:
    z = np.full((480, 640), z_mm)
    noisy = dm.add_disparity_noise(z, FX, BASELINE, 0.08, 1.2, np.random.default_rng(3))
    assert np.std(noisy) == pytest.approx(z_mm**2 * 0.08 / (FX * BASELINE), rel=0.05)
    # Neighbours are correlated (a blurred field), far pixels are not.
    d = noisy - noisy.mean()
    assert np.corrcoef(d[:, :-1].ravel(), d[:, 1:].ravel())[0, 1] > 0.5
    assert abs(np.corrcoef(d[:, :-20].ravel(), d[:, 20:].ravel())[0, 1]) < 0.05


def test_matcher_smoothing_flattens_a_bump_but_keeps_a_plane() -> None:
    rows, cols = np.mgrid[0:80, 0:80]
    plane = 600.0 + 0.5 * cols
    bump = 600.0 - 20.0 * np.exp(-((rows - 40) ** 2 + (cols - 40) ** 2) / 50.0)
    ids = np.zeros((80, 80), np.int32)
    roi = {0: (slice(0, 80), slice(0, 80))}
    flat_plane = dm.smooth_like_matcher(plane, ids, roi, 9, 1.0)
    np.testing.assert_allclose(flat_plane[10:-10, 10:-10], plane[10:-10, 10:-10], atol=0.05)
    flat_bump = dm.smooth_like_matcher(bump, ids, roi, 9, 0.8)
    assert flat_bump[40, 40] > bump[40, 40] + 3.0


def test_edges_get_mixed_values_between_the_two_sides() -> None:
    z = np.full((40, 40), 1500.0)
    z[:, 20:] = 500.0
    edges = dm.depth_edges(z, 0.04)
    mixed = dm.mix_edges(z, edges, 1.0, np.random.default_rng(0))
    changed = mixed[:, 19:21]
    assert np.all((changed > 500.0) & (changed < 1500.0))
    np.testing.assert_array_equal(mixed[:, :18], z[:, :18])


def test_dropouts_cover_about_the_requested_share() -> None:
    holes = dm.dropouts((480, 640), 0.01, 1.5, np.random.default_rng(1))
    assert holes.mean() == pytest.approx(0.01, rel=0.3)
