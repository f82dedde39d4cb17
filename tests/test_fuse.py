"""`fieldsize fuse RUN` rebuilds fruits.csv and the manifest's fruit counts from detections.csv with the run's
own tracker and the survey's fruit stage: on a complete run's detections.csv it gives the survey's table."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from conftest import assert_one_line_error, detections_only
from fieldsize.cli.app import app
from fieldsize.rebuild import RecordedTracks, flags_of, rebuild_fruit_table, tracks_of
from fieldsize.sinks.csv_sink import read_detections_csv
from fieldsize.sinks.fruits_csv import read_fruits_csv
from fieldsize.types import Flag

runner = CliRunner()


@pytest.fixture(scope="module")
def complete_run(tmp_path_factory: pytest.TempPathFactory, row_60: Path) -> Path:
    from fieldsize.survey import survey

    folder = tmp_path_factory.mktemp("fuse")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(folder))
        # Occluded sightings weigh nothing here, so that the share of their outline seen cannot matter: the
        # rebuilt table must equal the survey's to the CSV's rounding (test_fuse_outline_visible: weighed).
        survey(str(row_60), "tomato-d435", folder / "run", rerun=False, overrides=["fusion.occluded_weight=0"])
    return folder / "run"


def _occluded_tracks(run: Path) -> set[int]:
    return {r["track_id"] for r in read_detections_csv(run / "detections.csv") if "occluded" in r["flags"]}


@pytest.mark.slow
def test_fuse_of_a_complete_runs_detections_gives_the_surveys_fruit_table(complete_run: Path, tmp_path: Path) -> None:
    run = detections_only(complete_run, tmp_path / "run")
    result = runner.invoke(app, ["fuse", str(run)])
    assert result.exit_code == 0, result.output
    survey_fruit = read_fruits_csv(complete_run / "fruits.csv")
    rebuilt = read_fruits_csv(run / "fruits.csv")
    assert len(survey_fruit) >= 3
    assert [f.fruit_id for f in rebuilt] == [f.fruit_id for f in survey_fruit]
    assert any(_occluded_tracks(complete_run) & set(f.track_ids) for f in survey_fruit)  # the case is covered
    assert sum(f.sized for f in survey_fruit) >= 2
    for a, b in zip(survey_fruit, rebuilt):
        assert (a.sized, a.sightings, a.track_ids, a.first_frame, a.last_frame, a.class_name, a.flags) == (
            b.sized, b.sightings, b.track_ids, b.first_frame, b.last_frame, b.class_name, b.flags)
        # detections.csv rounds sizes to 0.01 mm and masses to 0.1 g, and fruits.csv rounds them again
        for name, tolerance in (("height_mm", 0.02), ("width_mm", 0.02), ("height_ci95_mm", 0.02),
                                ("width_ci95_mm", 0.02), ("mass_g", 0.2)):
            x, y = getattr(a, name), getattr(b, name)
            assert (math.isnan(x) and math.isnan(y)) or abs(x - y) <= tolerance + 1e-9, (a.fruit_id, name, x, y)
        for k in range(3):
            assert abs(a.row_center_mm[k] - b.row_center_mm[k]) <= 0.05, (a.fruit_id, a.row_center_mm, b.row_center_mm)
    assert "approximation" not in result.output  # occluded sightings weigh nothing: nothing is approximate

    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["fruit_table"].startswith("rebuilt from detections.csv at ")
    original = json.loads((complete_run / "manifest.json").read_text())["stats"]
    for key in ("fruits", "fruits_sized", "tracks_not_fruit", "tracks_unverified"):
        assert manifest["stats"][key] == original[key], key


@pytest.mark.slow
def test_fuse_never_replaces_a_fruits_csv_unasked(complete_run: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(complete_run, run)
    before = (run / "fruits.csv").read_bytes(), (run / "manifest.json").read_bytes()
    result = runner.invoke(app, ["fuse", str(run)])
    assert_one_line_error(result, "fruits.csv exists", "--overwrite")
    assert ((run / "fruits.csv").read_bytes(), (run / "manifest.json").read_bytes()) == before
    again = runner.invoke(app, ["fuse", str(run), "--overwrite"])
    assert again.exit_code == 0, again.output
    assert [f.fruit_id for f in read_fruits_csv(run / "fruits.csv")] == [
        f.fruit_id for f in read_fruits_csv(complete_run / "fruits.csv")]


@pytest.mark.slow
def test_fuse_says_what_it_cannot_rebuild_from(complete_run: Path, tmp_path: Path) -> None:
    run = detections_only(complete_run, tmp_path / "run")
    (run / "manifest.json").unlink()
    assert_one_line_error(runner.invoke(app, ["fuse", str(run)]), "manifest.json is missing")

    run = detections_only(complete_run, tmp_path / "untracked")
    manifest = json.loads((run / "manifest.json").read_text())
    manifest["plugins"].pop("tracker")
    manifest["profile"]["tracker"] = None
    (run / "manifest.json").write_text(json.dumps(manifest))
    assert_one_line_error(runner.invoke(app, ["fuse", str(run)]), "no tracker")
    assert not (run / "fruits.csv").exists()

    run = detections_only(complete_run, tmp_path / "nul")
    with open(run / "detections.csv", "ab") as f:
        f.write(b"1,\0\0\0\n")
    assert_one_line_error(runner.invoke(app, ["fuse", str(run)]), "detections.csv is corrupt")


def test_every_flag_reads_back_from_its_csv_name() -> None:
    every = 0
    for flag in Flag:
        if flag.value:
            assert flags_of(Flag.describe(int(flag)), 2) == int(flag)
            every |= int(flag)
    assert flags_of(Flag.describe(every), 2) == every and flags_of("", 2) == 0


def _row(frame: int, track: int, **extra: object) -> dict[str, object]:
    row: dict[str, object] = dict(frame=frame, timestamp_s=frame / 30, class_name="tomato", confidence=0.9, x1=10.0,
                                  y1=10.0, x2=60.0, y2=60.0, x_mm=1.0 * frame, y_mm=0.0, z_mm=600.0, height_mm=50.0,
                                  width_mm=52.0, mass_g=70.0, depth_mm=590.0, depth_valid_fraction=0.9, flags="",
                                  track_id=track)
    row.update(extra)
    return row


def test_tracks_the_tracker_never_confirmed_are_left_out() -> None:
    from fieldsize import registry

    tracker = registry.load("trackers", "iou-3d", {"min_hits": 5})
    rows = [_row(f, 0) for f in range(6)] + [_row(f, 1) for f in range(3)] + [_row(2, -1)]
    tracks = tracks_of(rows, 385.0, world=False)
    assert [len(t.sightings) for t in tracks] == [6, 3]  # -1: a detection no track took
    assert [t.track_id for t in RecordedTracks(tracker, tracks, single_frame=False).tracks()] == [0]
    assert [t.track_id for t in RecordedTracks(tracker, tracks, single_frame=True).tracks()] == [0, 1]


def test_sightings_ranged_by_a_reference_are_not_rebuilt() -> None:
    from fieldsize.rebuild import RebuildError

    manifest = {"plugins": {"tracker": {"name": "iou-3d", "options": {}}}, "profile": {"fusion": {}},
                "source": {"depth_intrinsics": {"fx": 385.0}}, "frames": 6}
    rows = [_row(f, 0) for f in range(6)]
    assert len(rebuild_fruit_table(manifest, rows).table) == 1
    with pytest.raises(RebuildError, match="reference"):
        rebuild_fruit_table(manifest, [_row(f, 0, flags="ranged_by_reference") for f in range(6)])
