"""detections.csv records each detection's `outline_visible`, so `fieldsize fuse` rebuilds fruits.csv as the
survey made it even where occluded sightings count (fusion.occluded_weight > 0, the default); a file from
before the column still rebuilds, saying it is approximate."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from conftest import detections_only
from fieldsize.cli.app import app
from fieldsize.sinks.csv_sink import COLUMNS, read_detections_csv
from fieldsize.sinks.fruits_csv import read_fruits_csv

runner = CliRunner()


@pytest.fixture(scope="module")
def occluded_run(tmp_path_factory: pytest.TempPathFactory, row_60: Path) -> Path:
    from fieldsize.survey import survey

    folder = tmp_path_factory.mktemp("fuse_outline")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(folder))
        survey(str(row_60), "tomato-d435", folder / "run", rerun=False, overrides=["fusion.occluded_weight=0.3"])
    return folder / "run"


def _assert_same_table(survey_csv: Path, rebuilt_csv: Path, tolerance_mm: float) -> None:
    survey_fruit, rebuilt = read_fruits_csv(survey_csv), read_fruits_csv(rebuilt_csv)
    assert [f.fruit_id for f in rebuilt] == [f.fruit_id for f in survey_fruit]
    for a, b in zip(survey_fruit, rebuilt):
        assert (a.sized, a.sightings, a.track_ids, a.flags) == (b.sized, b.sightings, b.track_ids, b.flags)
        for name in ("height_mm", "width_mm", "height_ci95_mm", "width_ci95_mm"):
            x, y = getattr(a, name), getattr(b, name)
            assert (math.isnan(x) and math.isnan(y)) or abs(x - y) <= tolerance_mm + 1e-9, (a.fruit_id, name, x, y)


@pytest.mark.slow
def test_fuse_reproduces_fruits_csv_where_occluded_sightings_count(occluded_run: Path, tmp_path: Path) -> None:
    rows = read_detections_csv(occluded_run / "detections.csv")
    occluded = [r for r in rows if "occluded" in r["flags"] and r["track_id"] >= 0]
    assert occluded and all(math.isfinite(r["outline_visible"]) for r in occluded)  # the case is covered
    assert any(r["outline_visible"] < 0.99 for r in occluded)  # and its share of the outline matters
    run = detections_only(occluded_run, tmp_path / "run")
    result = runner.invoke(app, ["fuse", str(run)])
    assert result.exit_code == 0, result.output
    assert "approximation" not in result.output and "occluded_weight" not in result.output
    # detections.csv rounds sizes to 0.01 mm and outline_visible to 0.001, and fruits.csv rounds again
    _assert_same_table(occluded_run / "fruits.csv", run / "fruits.csv", 0.02)


@pytest.mark.slow
def test_a_detections_csv_from_before_the_column_rebuilds_with_its_note(occluded_run: Path, tmp_path: Path) -> None:
    run = detections_only(occluded_run, tmp_path / "older")
    with open(occluded_run / "detections.csv", newline="") as f:
        table = list(csv.reader(f))
    drop = table[0].index("outline_visible")
    with open(run / "detections.csv", "w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows([row[:drop] + row[drop + 1:] for row in table])
    assert "outline_visible" not in read_detections_csv(run / "detections.csv")[0]  # an older file reads
    result = runner.invoke(app, ["fuse", str(run)])
    assert result.exit_code == 0, result.output
    assert "weighted by occluded_weight alone" in result.output
    assert [f.fruit_id for f in read_fruits_csv(run / "fruits.csv")] == [
        f.fruit_id for f in read_fruits_csv(occluded_run / "fruits.csv")]


def test_the_column_follows_the_track_id_and_older_headers_still_read(tmp_path: Path) -> None:
    names = list(COLUMNS)
    assert names.index("outline_visible") == names.index("track_id") + 1
    older = [c for c in names if c != "outline_visible"]
    path = tmp_path / "detections.csv"
    path.write_text(",".join(older) + "\n")
    assert read_detections_csv(path) == []
    path.write_text(",".join([c for c in older if c != "track_id"]) + "\n")
    assert read_detections_csv(path) == []
