"""The randomised scenes (`fieldsize synth random`) and the benchmarks' aggregation over them."""

from __future__ import annotations

import colorsys
import json
import math
from pathlib import Path

import numpy as np
import pytest

from fieldsize.synth import generate, load_truth
from fieldsize.synth.generate import image_size
from fieldsize.synth.objects import Backdrop, Fruit, Stem
from fieldsize.synth.rig import d435_rig
from fieldsize.synth.scenarios import (
    RANDOM_BACKGROUNDS,
    RANDOM_FRUIT_Z_MM,
    RANDOM_LIGHTS,
    RANDOM_SIZES,
    SCENARIOS,
    _directional_radius,
)


def _scene(seed: int, size: tuple[int, int] | None = None):  # type: ignore[no-untyped-def]
    w, h = size or image_size("random", seed)
    return SCENARIOS["random"].build(np.random.default_rng([seed, 0]), 1, d435_rig(w, h), seed=seed)


def _signature(scene) -> tuple:  # type: ignore[no-untyped-def]
    return (scene.info["background"], scene.info["light"], json.dumps(scene.info["distractors"]),
            tuple(tuple(np.round(f.center, 6)) for f in scene.fruit), tuple(f.ripeness for f in scene.fruit))


def test_a_seed_gives_the_same_scene_and_seeds_differ() -> None:
    assert _signature(_scene(3)) == _signature(_scene(3))
    signatures = {_signature(_scene(seed)) for seed in range(6)}
    assert len(signatures) == 6


def test_same_seed_same_bytes_other_seed_other_truth(tmp_path: Path) -> None:
    a = generate("random", tmp_path / "a.db3", frames=1, seed=7, width=256, height=192)
    b = generate("random", tmp_path / "b.db3", frames=1, seed=7, width=256, height=192)
    c = generate("random", tmp_path / "c.db3", frames=1, seed=8, width=256, height=192)
    assert a.truth.read_bytes() == b.truth.read_bytes()
    assert a.truth.read_bytes() != c.truth.read_bytes()
    scene_a, scene_b = (json.loads(p.read_text()) for p in (a.scene, b.scene))
    assert scene_a["scene"] == scene_b["scene"]


def test_the_draws_cover_backgrounds_lights_stages_sizes_and_the_working_range() -> None:
    scenes = [_scene(seed, (320, 240)) for seed in range(20)]
    assert {s.info["background"] for s in scenes[:5]} == set(RANDOM_BACKGROUNDS)  # they cycle with the seed
    assert {s.info["light"] for s in scenes[:3]} == set(RANDOM_LIGHTS)
    assert len({(s.info["background"], s.info["light"]) for s in scenes[:15]}) == 15
    fruit = [f for s in scenes for f in s.fruit]
    assert {f.ripeness for f in fruit} == {"green", "breaker", "half_ripe", "ripe"}
    widths = [f.width_mm for f in fruit]
    assert min(widths) < 30.0 and max(widths) > 85.0  # cherry to beefsteak
    assert any(f.height_mm > 1.2 * f.width_mm for f in fruit)  # plum-shaped
    z = [f.center[2] for f in fruit]
    assert RANDOM_FRUIT_Z_MM[0] <= min(z) < 450.0 and 850.0 < max(z) <= RANDOM_FRUIT_Z_MM[1]
    assert all(f.center[2] - max(f.radii) > 270.0 for f in fruit)
    assert sum(bool(s.info["clusters"]) for s in scenes) >= 8


def test_cluster_fruit_touch_a_neighbour() -> None:
    checked = 0
    for seed in range(8):
        scene = _scene(seed, (320, 240))
        by_id = {f.fruit_id: f for f in scene.fruit}
        for group in scene.info["clusters"]:
            assert len(group) >= 2
            for fid in group:
                f = by_id[fid]
                gaps = []
                for other in (by_id[o] for o in group if o != fid):
                    d = other.center - f.center
                    u = d / np.linalg.norm(d)
                    gaps.append(np.linalg.norm(d) - _directional_radius(f, u) - _directional_radius(other, u))
                assert min(gaps) == pytest.approx(0.3, abs=0.01)  # surfaces 0.3 mm apart along the centre line
                checked += 1
    assert checked >= 10


def test_image_sizes_are_drawn_per_seed_and_rendered(tmp_path: Path) -> None:
    sizes = {image_size("random", seed) for seed in range(20)}
    assert sizes <= set(RANDOM_SIZES) and len(sizes) >= 3
    assert image_size("random", 0, 320, 240) == (320, 240)  # an explicit size wins
    assert image_size("lab", 0) == (640, 480)
    seed = next(s for s in range(20) if image_size("random", s) == (848, 480))
    result = generate("random", tmp_path / "r.db3", frames=1, seed=seed)
    doc = json.loads(result.scene.read_text())
    assert (doc["color_intrinsics"]["width"], doc["color_intrinsics"]["height"]) == (848, 480)
    assert doc["scene"]["resolution"] == [848, 480]


def test_distractors_are_rendered_but_never_in_the_truth(tmp_path: Path) -> None:
    def distractors(scene):  # type: ignore[no-untyped-def]
        plates = [o for o in scene.objects if isinstance(o, Backdrop) and o.half_extent_mm is not None]
        posts = [o for o in scene.objects if isinstance(o, Stem) and o.radius > 30.0]
        return plates, posts

    seed = next(s for s in range(10) if all(distractors(_scene(s, (320, 240)))))  # painted plates and posts
    scene = _scene(seed, (320, 240))
    plates, posts = distractors(scene)
    assert len(scene.info["distractors"]) == len(plates) + len(posts)
    result = generate("random", tmp_path / "d.db3", frames=1, seed=seed, width=320, height=240)
    truth = load_truth(result.truth)
    doc = json.loads(result.scene.read_text())
    fruit_ids = {f.fruit_id for f in scene.objects if isinstance(f, Fruit)}
    assert set(truth["fruit_id"].tolist()) <= fruit_ids
    assert len(doc["fruit"]) == len(fruit_ids) and set(truth["class_name"].tolist()) == {"tomato"}
    for d in doc["scene"]["distractors"]:  # each in view, and no truth fruit box is a distractor's
        x1, y1, x2, y2 = d["box"]
        assert x2 > x1 and y2 > y1
        boxes = np.stack([truth["x1"], truth["y1"], truth["x2"], truth["y2"]], axis=1)
        assert not np.any(np.all(np.abs(boxes - np.array(d["box"])) < 1.0, axis=1))
    plates_seen = [d for d in doc["scene"]["distractors"] if d["kind"] == "painted_plate"]
    plate_colours = [colorsys.rgb_to_hsv(*d["rgb"]) for d in plates_seen]
    assert all((h * 360 < 50 or h * 360 > 330) and s > 0.6 for h, s, _ in plate_colours)  # fruit-coloured


def test_brown_backgrounds_are_dark_desaturated_orange() -> None:
    from fieldsize.synth import texture

    rng = np.random.default_rng(0)
    for make, value_range in ((texture.brown_soil, (0.3, 0.55)), (texture.bark, (0.25, 0.5)),
                              (texture.dead_leaves, (0.3, 0.6)), (texture.sand, (0.6, 0.85))):
        mean = make(rng, (600.0, 600.0)).image.reshape(-1, 3).mean(axis=0)
        h, s, v = colorsys.rgb_to_hsv(*mean)
        assert 15.0 < h * 360 < 45.0, make.__name__
        assert 0.25 < s < 0.75, make.__name__
        assert value_range[0] < v < value_range[1], make.__name__


def test_a_sky_gives_no_depth(tmp_path: Path) -> None:
    from fieldsize.sources import open_source

    seed = next(s for s in range(10) if _scene(s, (160, 120)).info["background"] == "sky")
    result = generate("random", tmp_path / "sky.db3", frames=1, seed=seed, width=160, height=120)
    with open_source(str(result.recording)) as source:
        frame = next(iter(source))
    assert np.mean(frame.depth == 0) > 0.5


def test_spread_is_mean_sample_sd_and_range_without_nan() -> None:
    from fieldsize.bench.random_scenes import spread

    s = spread([1.0, 2.0, 3.0, math.nan])
    assert (s.n, s.mean, s.std, s.min, s.max) == (3, 2.0, 1.0, 1.0, 3.0)
    one = spread([5.0])
    assert (one.n, one.mean, one.std) == (1, 5.0, 0.0)
    assert spread([]).n == 0 and math.isnan(spread([]).mean) and spread([]).text() == "-"
    assert s.text() == "2.0 ± 1.0 (1.0 to 3.0)"


def test_method_spreads_aggregate_per_scene_figures() -> None:
    from fieldsize.bench.accuracy import MethodResult, ScenarioResult
    from fieldsize.bench.random_scenes import method_spreads

    scenes = []
    for z_errors, located in (([3.0, -3.0], 2), ([6.0, 6.0, -6.0, -6.0], 4), ([], 0)):
        m = MethodResult("a", "b")
        m.score.errors["z_mm"] = list(z_errors)
        m.score.truths, m.score.located = 4, located
        scenes.append(ScenarioResult("random", [0], 1, 4, [m]))
    figures = method_spreads(scenes)["a + b"]
    assert figures["RMSE Z"].n == 2  # the scene that located nothing has no RMSE
    assert figures["RMSE Z"].mean == pytest.approx(4.5) and figures["RMSE Z"].min == 3.0
    assert figures["RMSE Z"].std == pytest.approx(math.sqrt(4.5))
    assert figures["located"].mean == pytest.approx(50.0) and figures["located"].n == 3


def test_stray_detections_are_told_apart() -> None:
    from fieldsize.bench.random_scenes import classify_stray, stray_detections

    truth_xyxy = np.array([[0.0, 0.0, 10.0, 10.0]])
    distractors = np.array([[50.0, 50.0, 90.0, 90.0]])
    assert classify_stray(np.array([2.0, 2.0, 16.0, 16.0]), truth_xyxy, distractors) == "fruit"
    assert classify_stray(np.array([60.0, 60.0, 70.0, 70.0]), truth_xyxy, distractors) == "distractor"
    assert classify_stray(np.array([100.0, 0.0, 120.0, 20.0]), truth_xyxy, distractors) == "background"
    truth = {0: {"xyxy": truth_xyxy}}
    seen = [(0, np.array([[0.0, 0.0, 10.0, 10.0], [60.0, 60.0, 70.0, 70.0], [2.0, 2.0, 16.0, 16.0]])),
            (1, np.array([[0.0, 0.0, 10.0, 10.0]]))]  # frame 1 has no truth fruit
    counts = stray_detections(seen, truth, [[50.0, 50.0, 90.0, 90.0]])
    assert counts["all"] == 4 and counts["distractor"] == 1 and counts["background"] == 1 and counts["fruit"] == 1


def test_synth_command_takes_a_size(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from fieldsize.cli.app import app

    out = tmp_path / "r.db3"
    result = CliRunner().invoke(app, ["synth", "random", "--out", str(out), "--frames", "1", "--seed", "2",
                                      "--size", "160x120"])
    assert result.exit_code == 0, result.output
    doc = json.loads(out.with_suffix(".scene.json").read_text())
    assert (doc["color_intrinsics"]["width"], doc["color_intrinsics"]["height"]) == (160, 120)
    assert doc["scenario"] == "random" and doc["scene"]["background"] == "dead_leaves"
    bad = CliRunner().invoke(app, ["synth", "lab", "--out", str(tmp_path / "x.db3"), "--size", "big"])
    assert bad.exit_code != 0 and "WIDTHxHEIGHT" in bad.output
