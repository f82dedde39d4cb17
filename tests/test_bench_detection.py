"""`fieldsize bench detection`: a profile's detector scored against labelled photos."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from fieldsize.bench.detection import DetectionScore, markdown, photo_frames, score_profiles
from fieldsize.errors import SourceError

COLOUR_PROFILE = """name: red-discs
detector:
  name: color
  options: {class_name: fruit, ranges: [{hue_deg: [330, 40]}], min_area_px: 50}
sampler: {name: bbox-median}
sizer: {name: bbox-thin-lens}
"""


def _photos(folder: Path) -> None:
    """Two photos: red discs on green leaves (one also holds a blue 'fruit' the detector cannot see), YOLO labels."""
    folder.mkdir()
    scenes = {"a": [(60, 60, 20, (200, 30, 20)), (160, 80, 25, (210, 60, 20))],
              "b": [(100, 100, 30, (200, 30, 20)), (220, 60, 20, (30, 40, 200))]}
    for stem, discs in scenes.items():
        bgr = np.zeros((160, 280, 3), np.uint8)
        bgr[:] = (40, 110, 40)[::-1]
        lines = []
        for x, y, r, rgb in discs:
            cv2.circle(bgr, (x, y), r, rgb[::-1], -1)
            lines.append(f"0 {x / 280:.6f} {y / 160:.6f} {(2 * r + 1) / 280:.6f} {(2 * r + 1) / 160:.6f}")
        cv2.imwrite(str(folder / f"{stem}.png"), bgr)
        (folder / f"{stem}.txt").write_text("\n".join(lines) + "\n")


def test_a_colour_detector_finds_the_red_fruit_and_misses_the_blue_one(tmp_path: Path) -> None:
    photos = tmp_path / "photos"
    _photos(photos)
    profile = tmp_path / "red.yaml"
    profile.write_text(COLOUR_PROFILE)
    (score,) = score_profiles(photos, photos, [str(profile)], [], 0.5)
    assert (score.true_positives, score.false_positives, score.false_negatives) == (3, 0, 1)
    assert score.precision == 1.0 and score.recall == pytest.approx(0.75)
    assert score.images == 2 and [row[0] for row in score.per_image] == ["a", "b"]
    report = markdown([score], photos, 0.5, "fieldsize bench detection photos")
    assert "| red-discs | color | 3 | 3 | 0 | 1 | 1.000 | 0.750 | 0.857 |" in report


def test_a_stricter_iou_turns_loose_boxes_into_misses_and_false_detections(tmp_path: Path) -> None:
    photos = tmp_path / "photos"
    _photos(photos)
    for label in photos.glob("*.txt"):  # labels twice as wide as the fruit
        rows = [line.split() for line in label.read_text().splitlines()]
        label.write_text("\n".join(f"0 {x} {y} {2 * float(w):.6f} {h}" for _, x, y, w, h in rows) + "\n")
    profile = tmp_path / "red.yaml"
    profile.write_text(COLOUR_PROFILE)
    (loose,) = score_profiles(photos, photos, [str(profile)], [], 0.3)
    (strict,) = score_profiles(photos, photos, [str(profile)], [], 0.7)
    assert loose.true_positives == 3
    assert strict.true_positives == 0 and strict.false_positives == 3 and strict.false_negatives == 4


def test_scores_are_nan_where_nothing_was_found_or_labelled() -> None:
    empty = DetectionScore("p", "d")
    assert np.isnan(empty.precision) and np.isnan(empty.recall) and np.isnan(empty.f1)


def test_a_folder_without_photos_or_with_a_broken_one_says_so(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="no photos"):
        photo_frames(tmp_path)
    (tmp_path / "x.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(SourceError, match="cannot read"):
        photo_frames(tmp_path)


def test_the_apple_orchard_profile_finds_most_labelled_apples(shared_data: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # The measurement that chose its detector (docs/benchmarks/detection.md): YOLOX with tiles against the
    # colour detector with red-apple ranges, on the real labelled photos.
    monkeypatch.chdir(Path(__file__).resolve().parents[1])  # the profile's model path is relative to the repository
    photos = shared_data / "images" / "apples_labelled"
    (apple, tomato) = score_profiles(photos, photos, ["apple-orchard", "tomato-d435"], [], 0.5)
    assert apple.true_positives + apple.false_negatives == 38
    assert apple.recall >= 0.7 and apple.precision >= 0.75
    assert apple.f1 > tomato.f1 + 0.3


def test_a_mosaic_puts_the_small_photos_in_one_large_frame_with_their_labels(tmp_path: Path) -> None:
    photos = tmp_path / "photos"
    _photos(photos)
    profile = tmp_path / "red.yaml"
    profile.write_text(COLOUR_PROFILE)
    (score,) = score_profiles(photos, photos, [str(profile)], [], 0.5, (640, 400))
    assert score.images == 1 and score.per_image[0][0] == "mosaic 640x400"
    assert (score.true_positives, score.false_positives, score.false_negatives) == (3, 0, 1)
    with pytest.raises(SourceError, match="small enough"):
        score_profiles(photos, photos, [str(profile)], [], 0.5, (200, 100))


def test_the_command_scores_a_profile_and_refuses_a_bad_mosaic(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from fieldsize.cli.app import app

    photos = tmp_path / "photos"
    _photos(photos)
    profile = tmp_path / "red.yaml"
    profile.write_text(COLOUR_PROFILE)
    report = tmp_path / "detection.md"
    runner = CliRunner()
    done = runner.invoke(app, ["bench", "detection", str(photos), "-p", str(profile), "--write", str(report)])
    assert done.exit_code == 0, done.output
    assert "| red-discs | color | 3 | 3 | 0 | 1 |" in report.read_text()
    bad = runner.invoke(app, ["bench", "detection", str(photos), "-p", str(profile), "--mosaic", "big"])
    assert bad.exit_code != 0 and "WIDTHxHEIGHT" in bad.output
