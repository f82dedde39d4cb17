"""`fieldsize export`: statistics, size classes, fractional class membership, writers, CLI and a synth row."""

from __future__ import annotations

import csv
import json
import math
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy import stats as scipy_stats
from typer.testing import CliRunner

from fieldsize import profile as profiles
from fieldsize.cli.app import app
from fieldsize.errors import ConfigError, SourceError
from fieldsize.export import (
    bands_scheme,
    build_report,
    choose_scheme,
    read_runs,
    write_outputs,
)
from fieldsize.export.report import ALL
from fieldsize.export.stats import membership, sample_size
from fieldsize.sinks.fruits_csv import COLUMNS

WIDTHS = [52.0, 55.0, 58.0, 61.0, 64.0, 66.0, 70.0, 75.0]


def write_run(folder: Path, fruits: list[dict], profile: str | None = "tomato-d435") -> Path:
    """A run folder with fruits.csv (fruits: dicts of width, ci, class_name, sized) and a manifest."""
    folder.mkdir(parents=True)
    with open(folder / "fruits.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for i, fr in enumerate(fruits):
            sized = fr.get("sized", True)
            width, height, ci = fr.get("width", 60.0), fr.get("height", 55.0), fr.get("ci", 0.0)
            mass = fr.get("mass", 0.52 * (height / 10) * (width / 10) ** 2)  # None: no mass model
            mass_cell = "" if mass is None else f"{mass:.1f}"
            cells = [f"{width:.2f}", f"{height:.2f}", f"{ci:.2f}", f"{ci:.2f}", mass_cell] if sized else [""] * 5
            w.writerow([i, fr.get("class_name", "tomato"), 10, int(sized), 0, 9, 0, 0, 700,
                        cells[1], cells[0], cells[3], cells[2], cells[4], "" if sized else "few_sightings"])
    if profile is not None:
        prof = profiles.load(profile)[0]
        (folder / "manifest.json").write_text(json.dumps({"profile": prof.model_dump(mode="json")}))
    return folder


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def row_of(report, size_class: str, class_name: str = "tomato"):
    (row,) = [r for r in report.total.rows if r.class_name == class_name and r.size_class == size_class]
    return row


def test_counts_shares_mean_sd_percentiles_ci_and_mass_of_hand_made_fruit(tmp_path):
    fruits = [{"width": w} for w in WIDTHS] + [{"sized": False}, {"sized": False}]
    runs = read_runs([write_run(tmp_path / "a", fruits)])
    report = build_report(runs, bands_scheme([60.0, 70.0], "width"), error=2.0)
    assert report.total.counted == {"tomato": 10} and report.total.not_sized == {"tomato": 2}
    total = row_of(report, ALL).summary
    sd = float(np.std(WIDTHS, ddof=1))
    assert total.count == 8 and total.mean == pytest.approx(62.625) and total.sd == pytest.approx(sd)
    assert total.percentiles[50] == pytest.approx(62.5) and total.percentiles[25] == pytest.approx(57.25)
    assert total.percentiles[5] == pytest.approx(53.05) and total.percentiles[95] == pytest.approx(73.25)
    half = scipy_stats.t.ppf(0.975, 7) * sd / math.sqrt(8)  # 2.365 * SD / sqrt(8)
    assert (total.ci95_low, total.ci95_high) == pytest.approx((62.625 - half, 62.625 + half))
    # seed 002 eq. 3 by hand: SD = 7.708 mm, e = 2 mm -> (1.96 * 7.708 / 2)^2 = 7.554^2 = 57.06 -> 58 fruit
    assert total.sd == pytest.approx(7.708, abs=1e-3) and total.sample_size == 58 == sample_size(7.708, 2.0)
    assert total.total_mass_g == pytest.approx(sum(round(0.52 * 5.5 * (w / 10) ** 2, 1) for w in WIDTHS), abs=0.01)
    small, mid, big = row_of(report, "<60"), row_of(report, "60-70"), row_of(report, ">=70")
    assert (small.count, mid.count, big.count) == (3, 3, 2)  # 70 is in the upper band: [lower, upper)
    assert (small.share, mid.share, big.share) == pytest.approx((3 / 8, 3 / 8, 2 / 8))
    assert mid.summary.mean == pytest.approx(np.mean([61, 64, 66]))
    assert big.summary.sample_size == math.ceil((1.96 * np.std([70, 75], ddof=1) / 2) ** 2)  # 25
    # without per-fruit intervals the expected counts are the hard counts, with no spread
    assert (small.expected, small.expected_sd) == pytest.approx((3.0, 0.0))


def test_a_fruit_straddling_a_boundary_counts_in_both_classes():
    scheme = bands_scheme([60.0], "width")
    # 60.5 +- 1.96 mm (sigma 1): P(< 60) = Phi(-0.5) = 0.3085
    p = membership(np.array([60.5, 50.0]), np.array([1.0, 1.0]), scheme)
    assert p[0] == pytest.approx([0.3085, 0.6915], abs=1e-4)
    assert p[1] == pytest.approx([1.0, 0.0], abs=1e-9) and p.sum(axis=1) == pytest.approx([1.0, 1.0])


def test_expected_counts_and_their_sd_from_the_per_fruit_intervals(tmp_path):
    fruits = [{"width": 60.5, "ci": 1.96}, {"width": 59.5, "ci": 1.96}, {"width": 50.0, "ci": 1.96}]
    report = build_report(read_runs([write_run(tmp_path / "a", fruits)]), bands_scheme([60.0], "width"), 2.0)
    low, high = row_of(report, "<60"), row_of(report, ">=60")
    assert (low.count, high.count) == (2, 1)
    p = scipy_stats.norm.cdf(-0.5)  # 0.3085 and 0.6915 below 60 for the two near ones
    assert low.expected == pytest.approx(p + (1 - p) + 1.0) and high.expected == pytest.approx(1.0)
    assert low.expected_sd == pytest.approx(math.sqrt(2 * p * (1 - p)))


def test_the_profile_schemes_are_used_by_default_and_by_name(tmp_path):
    runs = read_runs([write_run(tmp_path / "a", [{"width": w} for w in WIDTHS])])
    default = choose_scheme(runs, None, None, None)
    assert default.name == "eu-diameter" and default.axis == "width"
    report = build_report(runs, default, 2.0)
    assert [row_of(report, n).count for n in ("47-57", "57-67", "67-82")] == [2, 4, 2]
    trays = choose_scheme(runs, "trays-7kg", None, None)  # from the mango profile
    assert trays.axis == "mass" and [c.name for c in trays.classes][:3] == ["undersize", "22", "20"]
    assert trays.classes[1].lower == 302 and trays.classes[-1].upper == math.inf
    bands = choose_scheme(runs, "eu-diameter", [40.0, 50.0], "height")  # bands win
    assert bands.name == "bands" and bands.axis == "height" and len(bands.classes) == 3


def test_grades_in_a_profile_are_validated():
    base = profiles.resolve("apple-d435-yolox").read_text()
    good = base + "grades:\n  g: {axis: width, classes: [{name: s, max_mm: 60}, {name: l}]}\n"
    assert profiles.parse(good).grades["g"].classes[0].max_mm == 60
    for bad, message in (
        ("{axis: width, classes: [{name: s, max_mm: 60}, {name: l, max_mm: 50}]}", "increase"),
        ("{axis: mass, classes: [{name: s, max_mm: 60}, {name: l}]}", "max_g"),
        ("{axis: width, classes: [{name: s}, {name: l, max_mm: 50}]}", "only the last"),
        ("{axis: width, classes: [{name: s, max_mm: 60, colour: red}]}", "grades.g.classes.0.colour: unknown option"),
    ):
        with pytest.raises(ConfigError, match=message):
            profiles.parse(base + f"grades:\n  g: {bad}\n")
    assert profiles.parse(base).grades == {}  # optional


def test_two_runs_are_merged_and_kept_apart_per_run(tmp_path):
    a = write_run(tmp_path / "a", [{"width": w} for w in WIDTHS[:4]])
    b = write_run(tmp_path / "b", [{"width": w} for w in WIDTHS[4:]] + [{"width": 80.0, "class_name": "pepper"}])
    report = build_report(read_runs([a, b]), bands_scheme([60.0, 70.0], "width"), 2.0)
    assert report.total.counted == {"pepper": 1, "tomato": 8}
    assert row_of(report, ALL).summary.mean == pytest.approx(np.mean(WIDTHS))
    assert row_of(report, ">=70", "pepper").count == 1
    per_run = {name: {r.size_class: r.count for r in t.rows if r.class_name == "tomato"} for name, t in report.per_run.items()}
    assert per_run == {"a": {ALL: 4, "<60": 3, "60-70": 1, ">=70": 0}, "b": {ALL: 4, "<60": 0, "60-70": 2, ">=70": 2}}


def test_errors_are_one_line_and_say_what_to_do(tmp_path):
    with pytest.raises(SourceError, match="run folder not found"):
        read_runs([tmp_path / "missing"])
    (tmp_path / "untracked").mkdir()
    with pytest.raises(SourceError, match="neither fruits.csv nor detections.csv: give a run folder"):
        read_runs([tmp_path / "untracked"])
    with pytest.raises(SourceError, match="no fruit"):
        read_runs([write_run(tmp_path / "empty", [])])
    runs = read_runs([write_run(tmp_path / "a", [{"width": 60.0}])])
    with pytest.raises(ConfigError, match="unknown 'no-such'"):
        choose_scheme(runs, "no-such", None, None)
    with pytest.raises(ConfigError, match="increasing"):
        choose_scheme(runs, None, [50.0, 40.0], None)
    bare = read_runs([write_run(tmp_path / "bare", [{"width": 60.0}], profile=None)])
    with pytest.raises(ConfigError, match="no size classes"):
        choose_scheme(bare, None, None, None)


def test_csv_json_and_png_are_written(tmp_path):
    a = write_run(tmp_path / "a", [{"width": w, "ci": 3.0} for w in WIDTHS] + [{"sized": False}])
    b = write_run(tmp_path / "b", [{"width": 65.0, "class_name": "pepper"}])
    report = build_report(read_runs([a, b]), choose_scheme(read_runs([a]), None, None, None), 2.0)
    csv_path, json_path, png_path = write_outputs(report, tmp_path / "out" / "sizes.csv", also=("json", "png"))
    rows = read_csv(csv_path)
    assert len(rows) == 2 * (1 + 8)  # (all + 8 EU grades) per fruit class
    tomato = {r["size_class"]: r for r in rows if r["class_name"] == "tomato"}
    assert tomato[ALL]["count"] == "8" and tomato[ALL]["not_sized"] == "1" and tomato["57-67"]["count"] == "4"
    assert float(tomato["57-67"]["expected_count_sd"]) > 0 and tomato["102+"]["upper"] == ""
    data = json.loads(json_path.read_text())
    assert data["inputs"]["scheme"] == "eu-diameter" and data["inputs"]["runs"] == [str(a), str(b)]
    assert set(data["per_run"]) == {"a", "b"} and data["total"]["not_sized"] == {"pepper": 0, "tomato": 1}
    image = cv2.imread(str(png_path))
    assert image is not None and image.shape == (450, 1200, 3)  # two panels of 600 x 450 px
    plot = tmp_path / "elsewhere.png"
    assert write_outputs(report, tmp_path / "out" / "x.json", plot=plot, also=("csv",))[2] == plot and plot.is_file()
    with pytest.raises(ConfigError, match=r"\.csv, \.json, \.png or \.svg"):
        write_outputs(report, tmp_path / "out.txt")


def test_the_cli_exports_and_reports_errors_in_one_line(tmp_path):
    run = write_run(tmp_path / "a", [{"width": w} for w in WIDTHS])
    runner = CliRunner()
    result = runner.invoke(app, ["export", str(run), "--out", str(tmp_path / "s.json"), "--bands", "60,70"])
    assert result.exit_code == 0, result.output
    assert json.loads((tmp_path / "s.json").read_text())["inputs"]["classes"][1] == {"name": "60-70", "lower": 60.0, "upper": 70.0}
    result = runner.invoke(app, ["export", str(tmp_path / "nope"), "--out", str(tmp_path / "s.csv")])
    assert result.exit_code == 1 and "error: run folder not found" in result.output
    result = runner.invoke(app, ["export", str(run), "--out", str(tmp_path / "s.csv"), "--scheme", "trays"])
    assert result.exit_code == 1 and "--scheme: unknown 'trays'" in result.output


def truth_fruit_of_each_track(recording: Path, run: Path) -> dict[int, int]:
    """fruit_id in fruits.csv -> the truth fruit_id most of its detections' boxes match (IoU >= 0.3)."""
    from fieldsize.evaluate import match, read_truth
    from fieldsize.sinks import read_detections_csv

    truth = read_truth(recording.with_suffix(".truth.csv"))
    rows = read_detections_csv(run / "detections.csv")
    votes: dict[int, Counter] = {}
    for frame, t in truth.items():
        frame_rows = [r for r in rows if r["frame"] == frame]
        if frame_rows:
            pred = np.array([[r["x1"], r["y1"], r["x2"], r["y2"]] for r in frame_rows])
            for p, q in match(pred, t["xyxy"], 0.3):
                votes.setdefault(frame_rows[p]["track_id"], Counter())[int(t["fruit_id"][q])] += 1
    return {track: counter.most_common(1)[0][0] for track, counter in votes.items()}


@pytest.mark.slow
def test_two_synth_row_surveys_export_the_true_class_counts(tmp_path, monkeypatch):
    from fieldsize.export.stats import hard_classes
    from fieldsize.survey import survey
    from fieldsize.synth import generate

    monkeypatch.setenv("HOME", str(tmp_path))
    runs, true_widths, detectable = [], [], 0
    for seed in (1, 2):
        recording = generate("row", tmp_path / f"row{seed}.db3", frames=60, seed=seed).recording
        survey(str(recording), "tomato-d435", tmp_path / f"run{seed}", rerun=False)
        truth_rows = read_csv(recording.with_suffix(".truth.csv"))
        width = {int(r["fruit_id"]): float(r["width_mm"]) for r in truth_rows}
        detectable += len({r["fruit_id"] for r in truth_rows if r["ripeness"] != "green"})  # colour detector
        truth_of = truth_fruit_of_each_track(recording, tmp_path / f"run{seed}")
        fruits = read_csv(tmp_path / f"run{seed}" / "fruits.csv")
        matched = [truth_of[int(f["fruit_id"])] for f in fruits]
        assert len(set(matched)) == len(matched)  # no fruit counted twice
        true_widths += [width[t] for t, f in zip(matched, fruits) if f["sized"] == "1"]
        runs.append(tmp_path / f"run{seed}")
    reference = tmp_path / "truth.csv"  # the sized fruit's true widths, as a caliper sample would give them
    reference.write_text("class_name,width_mm\n" + "".join(f"tomato,{w}\n" for w in true_widths))
    result = CliRunner().invoke(
        app, ["export", *map(str, runs), "--out", str(tmp_path / "row.csv"), "--also", "json,png", "--reference",
              str(reference)]
    )
    assert result.exit_code == 0, result.output
    data = json.loads((tmp_path / "row.json").read_text())
    counted = data["total"]["counted"]["tomato"]
    assert detectable * 0.8 <= counted <= detectable  # of the ripe-to-breaker truth fruit
    classes = data["inputs"]["classes"]
    scheme = bands_scheme([c["upper"] for c in classes[:-1]], "width")
    true_counts = np.bincount(hard_classes(np.array(true_widths), scheme), minlength=len(classes))
    rows = {r["size_class"]: r for r in data["total"]["rows"] if r["size_class"] != ALL}
    for c, truth_count in zip(classes, true_counts):
        row = rows[c["name"]]
        assert abs(row["expected_count"] - truth_count) <= 2 * row["expected_count_sd"] + 1e-9, c["name"]
        assert row["reference_count"] == truth_count
    # enough sized fruit, spread over several classes, for the comparison to say something
    assert sum(true_counts) == len(true_widths) >= 8 and np.count_nonzero(true_counts) >= 3
    image = cv2.imread(str(tmp_path / "row.png"))
    assert image is not None and image.shape == (450, 600, 3)


def test_the_mass_axis_grades_by_mass_g_with_a_propagated_sigma(tmp_path):
    from fieldsize.export.schemes import graded_values

    runs = read_runs([write_run(tmp_path / "a", [{"width": 60.0, "height": 50.0, "ci": 1.96}])])
    trays = choose_scheme(runs, "trays-7kg", None, None)
    value, sigma = graded_values(runs[0].fruits, trays)
    mass = 0.52 * 5.0 * 6.0**2  # 93.6 g: M = k L W^2 with L the height
    assert value[0] == pytest.approx(mass, abs=0.05)
    assert sigma[0] == pytest.approx(mass * math.hypot(1 / 50.0, 2 / 60.0), rel=1e-3)  # sigma 1 mm on each
    assert row_of(build_report(runs, trays, 40.0), "undersize").count == 1
    massless = write_run(tmp_path / "b", [{"width": 60.0, "mass": None}])
    with pytest.raises(ConfigError, match="no mass_g"):
        build_report(read_runs([massless]), trays, 40.0)


def test_a_reference_sample_is_counted_per_class_beside_the_survey(tmp_path):
    from fieldsize.export.reference import read_reference

    run = write_run(tmp_path / "run", [{"width": w} for w in WIDTHS])
    truth = tmp_path / "truth.csv"  # a synth truth file: each fruit once per frame
    truth.write_text("frame,fruit_id,width_mm,height_mm\n0,1,50.0,45\n1,1,50.0,45\n0,2,62.5,55\n0,3,71.0,60\n")
    reference = read_reference(truth, ["tomato"])
    assert [f.width_mm for f in reference] == [50.0, 62.5, 71.0] and {f.class_name for f in reference} == {"tomato"}
    loaded = read_runs([run])
    report = build_report(loaded, bands_scheme([55, 65], "width"), 2.0, reference, str(truth))
    assert [row_of(report, name).reference_count for name in ("<55", "55-65", ">=65")] == [1, 1, 1]
    assert row_of(report, ALL).reference_count == 3
    paths = write_outputs(report, tmp_path / "out.csv", also=("json",))
    assert [r["reference_count"] for r in read_csv(paths[0])] == ["3", "1", "1", "1"]
    assert json.loads(paths[1].read_text())["inputs"]["reference"] == str(truth)

    two_classes = tmp_path / "two.csv"
    two_classes.write_text("width_mm\n60\n")
    with pytest.raises(ConfigError, match="give each reference fruit a class_name"):
        read_reference(two_classes, ["apple", "tomato"])
    no_sizes = tmp_path / "none.csv"
    no_sizes.write_text("fruit_id,colour\n1,red\n")
    with pytest.raises(SourceError, match="no height_mm, width_mm, mass_g column"):
        read_reference(no_sizes, ["tomato"])
