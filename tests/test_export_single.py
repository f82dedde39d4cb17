"""Single frames, static scenes and `fieldsize export` (issue 11): every tracker on a one-frame folder, export
from detections.csv, exactly the file asked for, no silent overwrite, no run counted twice, unfinished runs
warned, and CSV numbers without exponents."""

from __future__ import annotations

import csv
import json
import re
import shlex
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from conftest import make_intrinsics, sphere_on_wall_mm
from fieldsize import profile as profiles
from fieldsize.cli.app import app
from fieldsize.sinks.csv_sink import COLUMNS as DETECTION_COLUMNS
from test_export import WIDTHS, read_csv, write_run

ROOT = Path(__file__).resolve().parents[1]
TOMATO = ROOT / "plugins" / "fieldsize_builtin" / "profiles" / "tomato-d435.yaml"
CENTRES_X_MM = (-120.0, 0.0, 120.0)  # three 60 mm tomatoes in a row, 600 mm away, before a wall at 900 mm


def write_scene(folder: Path, frames: int = 1) -> Path:
    """A folder input (camera.yaml, color/, depth/) of `frames` identical frames: a static scene."""
    intr = make_intrinsics()
    (folder / "color").mkdir(parents=True)
    (folder / "depth").mkdir()
    (folder / "camera.yaml").write_text(yaml.safe_dump({"color": intr.to_dict(), "depth_scale": 0.001}))
    depth = np.full((intr.height, intr.width), 900.0)
    rgb = np.full((intr.height, intr.width, 3), (60, 110, 50), np.uint8)
    for x in CENTRES_X_MM:
        d, hit = sphere_on_wall_mm(intr, np.array([x, 0.0, 600.0]), 30.0, 900.0)
        depth, rgb[hit] = np.minimum(depth, d), (200, 30, 20)
    for i in range(frames):
        cv2.imwrite(str(folder / "color" / f"{i:06d}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(folder / "depth" / f"{i:06d}.png"), np.round(depth).astype(np.uint16))
    return folder


def write_profile(path: Path, tracker: str | None) -> Path:
    """tomato-d435 with another tracker (None: no tracker, so no fruits.csv) and no recording."""
    doc = yaml.safe_load(TOMATO.read_text())
    doc["name"] = f"single-{tracker or 'untracked'}"
    doc["recording"] = {"rerun": False}
    if tracker is None:
        doc.pop("tracker", None)
    else:
        doc["tracker"] = {"name": tracker}
    path.write_text(yaml.safe_dump(doc))
    return path


def survey(tmp_path: Path, tracker: str | None, frames: int = 1) -> Path:
    scene = write_scene(tmp_path / f"scene{frames}", frames)
    profile = write_profile(tmp_path / f"{tracker}.yaml", tracker)
    out = tmp_path / f"run-{tracker}-{frames}"
    result = CliRunner().invoke(app, ["survey", str(scene), "-p", str(profile), "--no-rerun", "-q", "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert "Traceback" not in result.output
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"
    return out


def export(*args: str) -> object:
    return CliRunner().invoke(app, ["export", *args])


# 1. tracker none on a one-frame folder: was `ValueError: negative dimensions are not allowed`
def test_tracker_none_surveys_a_one_frame_folder(tmp_path):
    from fieldsize.camera_motion import estimate_camera_path
    from fieldsize.tracks import Sighting, Track

    run = survey(tmp_path, "none")
    fruits = read_csv(run / "fruits.csv")
    assert len(fruits) == 3 and all(f["sized"] == "1" for f in fruits)  # one frame sizes its fruit
    assert all(float(f["width_mm"]) == pytest.approx(60.0, abs=3.0) for f in fruits)
    # the camera path of one frame is the still one
    s = Sighting(frame=4, class_name="tomato", confidence=0.9, center_mm=(0.0, 0.0, 600.0), height_mm=60.0,
                 width_mm=60.0, mass_g=110.0, depth_valid_fraction=1.0, flags=0, focal_px=615.0)
    path = estimate_camera_path([Track(0, [s]), Track(1, [s])])
    assert path.positions_mm.shape == (1, 3) and not path.positions_mm.any()


# 2. iou-3d on a one-frame folder: was no fruit at all (a track needs min_hits = 5 sightings)
def test_iou_3d_counts_and_sizes_the_fruit_of_a_one_frame_folder(tmp_path):
    fruits = read_csv(survey(tmp_path, "iou-3d") / "fruits.csv")
    assert len(fruits) == 3 and all(f["sized"] == "1" and f["flags"] == "" for f in fruits)


@pytest.mark.parametrize("tracker", ["none", "iou-3d"])
def test_every_tracker_surveys_a_static_scene(tmp_path, tracker):
    fruits = read_csv(survey(tmp_path, tracker, frames=6) / "fruits.csv")
    assert len(fruits) == (18 if tracker == "none" else 3)  # none: a fruit per detection
    xs = sorted({round(float(f["row_x_mm"])) for f in fruits})
    assert xs == pytest.approx(list(CENTRES_X_MM), abs=3.0)  # no camera motion: the row frame is the camera's


def write_detections(folder: Path, rows: list[dict], profile: str = "mango-kinect2", status: str = "complete") -> Path:
    """A run folder of a profile without a tracker: detections.csv and the manifest, no fruits.csv."""
    folder.mkdir(parents=True)
    with open(folder / "detections.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(DETECTION_COLUMNS), restval="")
        w.writeheader()
        for row in rows:
            w.writerow({"frame": 0, "timestamp_s": "0.000000", "confidence": "0.9", "x1": 1, "y1": 1, "x2": 9,
                        "y2": 9, "depth_valid_fraction": "1.000", "track_id": "", **row})
    prof = profiles.load(profile)[0]
    (folder / "manifest.json").write_text(json.dumps({"status": status, "profile": prof.model_dump(mode="json")}))
    return folder


# 3. export from detections.csv: was "has no fruits.csv"; and the README's own example
def test_export_reads_detections_csv_when_there_is_no_fruits_csv(tmp_path):
    run = survey(tmp_path, None)  # a profile without a tracker: no fruits.csv
    assert not (run / "fruits.csv").exists()
    result = export(str(run), "--out", str(tmp_path / "s.csv"), "--bands", "50,70")
    assert result.exit_code == 0, result.output
    assert "source: detections" in result.output and "has no fruits.csv" in result.output
    rows = {r["size_class"]: r for r in read_csv(tmp_path / "s.csv")}
    assert rows["all"]["count"] == "3" and rows["50-70"]["count"] == "3" and rows["all"]["not_sized"] == "0"
    assert {r["source"] for r in rows.values()} == {"detections"}

    # the fruit table's trust rules: not_fruit and reference objects are no fruit, an edge-cut one is not sized
    mango = {"class_name": "mango", "height_mm": "110", "width_mm": "80", "mass_g": "352.0"}
    other = write_detections(tmp_path / "flags", [
        mango, {**mango, "flags": "not_fruit|flat"}, {**mango, "flags": "reference"}, {**mango, "flags": "edge_cut"},
        {**mango, "flags": "depth_unchecked"},
    ])
    result = export(str(other), "--out", str(tmp_path / "f.json"), "--scheme", "trays-7kg")
    assert result.exit_code == 0, result.output
    data = json.loads((tmp_path / "f.json").read_text())
    assert data["source"] == "detections" and data["inputs"]["sources"] == {"flags": "detections"}
    assert data["total"]["counted"] == {"mango": 3} and data["total"]["not_sized"] == {"mango": 1}


def test_the_readme_export_example_runs_as_written(tmp_path, monkeypatch):
    (line,) = [ln for ln in (ROOT / "README.md").read_text().splitlines() if "export runs/tree7" in ln]
    args = shlex.split(line.split("#")[0])
    assert args[:2] == ["fieldsize", "export"]
    monkeypatch.chdir(tmp_path)
    masses = [330.0, 350.0, 400.0, 520.0, 700.0]  # a mango tree photographed once (mango-kinect2 has no tracker)
    write_detections(Path("runs/tree7"), [
        {"class_name": "mango", "height_mm": "120", "width_mm": "85", "mass_g": f"{m:.1f}"} for m in masses
    ])
    result = CliRunner().invoke(app, args[1:])
    assert result.exit_code == 0, result.output
    out = Path(args[args.index("--out") + 1])
    rows = {r["size_class"]: r for r in read_csv(out)}
    assert rows["all"]["count"] == "5" and rows["22"]["count"] == "1" and rows["10"]["count"] == "1"
    assert [p.name for p in tmp_path.iterdir() if p.is_file()] == [out.name]


# 4. exactly the file named: was FILE.csv, FILE.json and FILE.png whatever the suffix
def test_export_writes_exactly_the_file_named_and_its_siblings_only_when_asked(tmp_path):
    run = write_run(tmp_path / "a", [{"width": w} for w in WIDTHS])
    out = tmp_path / "out"
    result = export(str(run), "--out", str(out / "s.json"), "--bands", "60,70")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["s.json"]
    result = export(str(run), "--out", str(out / "t.csv"), "--bands", "60,70", "--also", "json,svg")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["s.json", "t.csv", "t.json", "t.svg"]
    assert (out / "t.svg").read_text().lstrip().startswith("<?xml")
    result = export(str(run), "--out", str(out / "h.png"), "--bands", "60,70")
    assert result.exit_code == 0 and cv2.imread(str(out / "h.png")) is not None
    assert not (out / "h.csv").exists()


# 5. no silent overwrite: was rewritten without a word
def test_export_refuses_to_overwrite_unless_told(tmp_path):
    run = write_run(tmp_path / "a", [{"width": w} for w in WIDTHS])
    target = tmp_path / "s.csv"
    target.write_text("keep me\n")
    result = export(str(run), "--out", str(target), "--bands", "60,70")
    assert result.exit_code == 1
    assert result.output.strip().count("\n") == 0 and "exists" in result.output and "--overwrite" in result.output
    assert target.read_text() == "keep me\n"
    (tmp_path / "t.json").write_text("{}")  # a sibling asked for with --also is protected too
    result = export(str(run), "--out", str(tmp_path / "t.csv"), "--also", "json", "--bands", "60,70")
    assert result.exit_code == 1 and not (tmp_path / "t.csv").exists()
    result = export(str(run), "--out", str(target), "--bands", "60,70", "--overwrite")
    assert result.exit_code == 0, result.output
    assert read_csv(target)[0]["count"] == str(len(WIDTHS))
    before = (run / "fruits.csv").read_text()  # not even --overwrite replaces an input
    result = export(str(run), "--out", str(run / "fruits.csv"), "--bands", "60,70", "--overwrite")
    assert result.exit_code == 1 and "is an input" in result.output and (run / "fruits.csv").read_text() == before


# 6. a run given twice: was counted twice
def test_export_refuses_a_run_given_twice(tmp_path, monkeypatch):
    write_run(tmp_path / "runs" / "a", [{"width": w} for w in WIDTHS])
    monkeypatch.chdir(tmp_path)
    result = export("runs/a", "./runs/a/", "--out", "s.csv", "--bands", "60,70")
    assert result.exit_code == 1 and "given twice" in result.output
    assert result.output.strip().count("\n") == 0 and not Path("s.csv").exists()
    result = export("runs/a", str(tmp_path / "runs" / "a"), "--out", "s.csv", "--bands", "60,70")
    assert result.exit_code == 1 and "given twice" in result.output


# 7. an unfinished run: was exported without a word
def test_export_warns_about_an_unfinished_run(tmp_path):
    done = write_run(tmp_path / "done", [{"width": w} for w in WIDTHS])
    cut = write_run(tmp_path / "cut", [{"width": w} for w in WIDTHS[:3]])
    for run, status in ((done, "complete"), (cut, "interrupted")):
        manifest = json.loads((run / "manifest.json").read_text())
        (run / "manifest.json").write_text(json.dumps({**manifest, "status": status}))
    result = export(str(done), str(cut), "--out", str(tmp_path / "s.json"), "--bands", "60,70")
    assert result.exit_code == 0, result.output
    warnings = [ln for ln in result.output.splitlines() if ln.startswith("warning:")]
    assert len(warnings) == 1 and str(cut) in warnings[0] and "interrupted" in warnings[0]
    data = json.loads((tmp_path / "s.json").read_text())
    assert data["inputs"]["status"] == {"done": "complete", "cut": "interrupted"} and len(data["warnings"]) == 1
    assert data["total"]["counted"] == {"tomato": len(WIDTHS) + 3}  # exported all the same


# 8. numbers: was `3.761e-71` for a class a fruit is all but certainly not in
def test_export_csv_numbers_have_fixed_decimals_and_no_exponents(tmp_path):
    run = write_run(tmp_path / "a", [{"width": 60.0, "ci": 2.2}, {"width": 65.0, "ci": 2.2}])
    result = export(str(run), "--out", str(tmp_path / "s.csv"), "--bands", "40,50,60,70")
    assert result.exit_code == 0, result.output
    text = (tmp_path / "s.csv").read_text()
    assert not re.search(r"\de[-+]?\d", text), text
    rows = {r["size_class"]: r for r in read_csv(tmp_path / "s.csv")}
    assert rows["<40"]["expected_count"] == "0" and rows["<40"]["share"] == "0"
    assert re.fullmatch(r"\d+\.\d{2}", rows["60-70"]["expected_count"]) and rows["60-70"]["share"] == "1.0000"
    assert rows["all"]["mean"] == "62.50" and rows["60-70"]["lower"] == "60" and rows["all"]["total_mass_g"]
