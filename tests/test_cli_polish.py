"""Issue 11, the CLI's polish: progress with a total, help without value placeholders for flags and with
`-h`, `survey --set` profile overrides, no silent overwrite of a run, no empty folder from a failed run."""

import json
import re

import pytest
from typer.testing import CliRunner

from conftest import assert_one_line_error
from fieldsize.cli.app import app
from fieldsize.cli.progress import SurveyProgress, expected_frames

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def survey(lab_recording, out, *extra):
    return invoke("survey", lab_recording, "--out", out, "--no-rerun", "--quiet", *extra)


# ---------------------------------------------------------------- progress


def test_progress_lines_without_a_terminal_show_the_total(lab_recording, tmp_path):
    # CliRunner's stderr is no terminal: plain lines instead of a bar, with the recording's frame count.
    result = invoke("survey", lab_recording, "--out", tmp_path / "run", "--no-rerun")
    assert result.exit_code == 0, result.output
    lines = [line for line in result.output.splitlines() if line.startswith("survey: ")]
    assert lines, result.output
    assert "0/?" not in result.output
    assert re.match(r"survey: \d+/6 frames \(\d+%\)", lines[0]), lines
    assert lines[-1].startswith("survey: 6/6 frames (100%)"), lines
    # --max-frames bounds the total; --quiet prints no progress at all.
    capped = invoke("survey", lab_recording, "--out", tmp_path / "capped", "--no-rerun", "--max-frames", "2")
    assert "survey: 2/2 frames (100%)" in capped.output, capped.output
    assert "survey: " not in survey(lab_recording, tmp_path / "quiet").output


def test_expected_frames_from_source_info():
    assert expected_frames({"kind": "folder", "frames": 40}) == 40
    assert expected_frames({"kind": "realsense-recording", "recorded_color_frames": 120}) == 120
    assert expected_frames({"kind": "realsense-recording", "recorded_color_frames": 120}, max_frames=10) == 10
    assert expected_frames({"kind": "realsense-recording", "recorded_color_frames": None}) is None
    assert expected_frames({"kind": "live"}) is None
    assert expected_frames({"kind": "live"}, max_frames=30) == 30


def test_plain_progress_every_tenth_or_50_frames_with_eta():
    from rich.console import Console

    console = Console(record=True, width=200, force_terminal=False)
    with SurveyProgress(console) as progress:
        progress.start(1000)
        for _ in range(1000):
            progress.advance(25.0, 3)
    lines = console.export_text().splitlines()
    assert len(lines) == 20  # every 50 frames
    assert lines[0] == "survey: 50/1000 frames (5%), 25.0 frames/s, 3 detections, ETA 0:00:38"
    assert lines[-1].startswith("survey: 1000/1000 frames (100%)")
    console = Console(record=True, width=200, force_terminal=False)
    with SurveyProgress(console) as progress:
        progress.start(None)  # unknown total: every 50 frames, and the last count at the end
        for _ in range(120):
            progress.advance(float("nan"), 0)
    assert console.export_text().splitlines() == [
        "survey: 50 frames, - frames/s, 0 detections",
        "survey: 100 frames, - frames/s, 0 detections",
        "survey: 120 frames, - frames/s, 0 detections",
    ]


# ---------------------------------------------------------------- help

COMMANDS = [
    [], ["survey"], ["synth"], ["record"], ["export"], ["review"], ["plugins"], ["plugins", "list"],
    ["plugins", "show"], ["profiles"], ["bench"], ["bench", "speed"], ["bench", "accuracy"], ["bench", "counting"],
    ["bench", "export"], ["bench", "detection"], ["calibrate"], ["calibrate", "intrinsics"], ["calibrate", "mount"],
    ["calibrate", "distance"], ["calibrate", "depth-quality"],
]


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: " ".join(c) or "fieldsize")
def test_h_is_help_and_flags_show_no_value_placeholder(command):
    long = invoke(*command, "--help")
    short = invoke(*command, "-h")
    assert long.exit_code == 0 and short.exit_code == 0, short.output
    assert short.output == long.output
    assert "Usage: fieldsize" in short.output
    assert "<bool>" not in short.output


def test_survey_help_lists_flags_bare_and_the_input_as_INPUT():
    text = invoke("survey", "-h").output
    assert "[INPUT]" in text
    for flag in ("--no-rerun", "--quiet", "--overwrite", "--help"):
        row = next(line for line in text.splitlines() if flag in line)
        assert "<" not in row, row  # no `<bool>` between the flag and its help
    assert "PATH=VALUE" in text  # an option that takes a value keeps its placeholder


def test_bench_and_plugins_list_help_describe_what_they_do():
    bench = invoke("bench", "-h").output
    for what in ("speed", "accuracy", "counting", "export", "detection", "--write"):
        assert what in bench.split("Options")[0], bench
    listed = invoke("plugins", "list", "-h").output
    for kind in ("detectors", "samplers", "sizers", "trackers", "sources"):
        assert kind in listed, listed


def test_input_arguments_are_named_INPUT_everywhere():
    for command in (["survey"], ["bench", "speed"], ["calibrate", "registration"], ["calibrate", "depth-quality"],
                    ["calibrate", "mount"], ["calibrate", "intrinsics"]):
        usage = invoke(*command, "-h").output
        assert "INPUT" in usage.split("\n\n")[0] + usage, (command, usage)
        assert "[input]" not in usage and "{input}" not in usage and "{inputs}" not in usage, usage


# ---------------------------------------------------------------- --set overrides


def test_set_overrides_a_profile_option_and_is_recorded(lab_recording, tmp_path):
    plain = survey(lab_recording, tmp_path / "plain")
    assert plain.exit_code == 0, plain.output
    one = survey(lab_recording, tmp_path / "one", "--set", "detector.options.max_detections=1",
                 "--set", "recording.jpeg_quality=50")
    assert one.exit_code == 0, one.output
    rows_plain = (tmp_path / "plain" / "detections.csv").read_text().splitlines()[1:]
    rows_one = (tmp_path / "one" / "detections.csv").read_text().splitlines()[1:]
    per_frame = {}
    for row in rows_one:
        per_frame[row.split(",")[0]] = per_frame.get(row.split(",")[0], 0) + 1
    assert len(rows_plain) > len(rows_one) and max(per_frame.values()) == 1
    manifest = json.loads((tmp_path / "one" / "manifest.json").read_text())
    assert manifest["profile_overrides"] == ["detector.options.max_detections=1", "recording.jpeg_quality=50"]
    assert manifest["plugins"]["detector"]["options"]["max_detections"] == 1
    assert manifest["profile"]["recording"]["jpeg_quality"] == 50
    assert json.loads((tmp_path / "plain" / "manifest.json").read_text())["profile_overrides"] == []


@pytest.mark.parametrize("setting, fragment", [
    ("detector.options.max_detections=0", "detector.options.max_detections:"),  # a plugin option, out of range
    ("detector.options.max_detections=many", "detector.options.max_detections:"),
    ("detector.options.no_such_option=1", "detector.options.no_such_option: unknown option"),
    ("recording.jpeg_quality=5", "recording.jpeg_quality:"),  # a profile field, out of range
    ("recording.nope=1", "recording.nope:"),
    ("detector.name.deeper=1", "detector.name.deeper: detector.name is a str"),
    ("detector.options.max_detections", "expected PATH=VALUE"),
    ("detector..x=1", "expected PATH=VALUE"),
])
def test_bad_set_is_one_line_naming_the_path(lab_recording, tmp_path, setting, fragment):
    out = tmp_path / "o"
    assert_one_line_error(survey(lab_recording, out, "--set", setting), fragment)
    assert not out.exists()  # refused before anything was written


def test_set_values_parse_as_yaml():
    from fieldsize.profile import apply_overrides, parse_override

    assert parse_override("a.b=0.3") == ("a.b", 0.3)
    assert parse_override("a.b=[1, 2]") == ("a.b", [1, 2])
    assert parse_override("a.b=true") == ("a.b", True)
    assert parse_override("a.b=x=y") == ("a.b", "x=y")
    assert apply_overrides({"a": {"c": 1}}, ["a.b=2", "t.name=iou"]) == {"a": {"c": 1, "b": 2}, "t": {"name": "iou"}}


# ---------------------------------------------------------------- --out onto an earlier run


def test_out_onto_an_existing_run_is_refused_and_overwrite_replaces_it(lab_recording, tmp_path):
    out = tmp_path / "run"
    first = invoke("survey", lab_recording, "--out", out, "--quiet", "--max-frames", "2")
    assert first.exit_code == 0, first.output
    assert (out / "recording.rrd").is_file()
    (out / "review.rbl").write_bytes(b"stale blueprint")
    (out / "notes.txt").write_text("my notes")
    before = (out / "manifest.json").read_text()
    assert_one_line_error(survey(lab_recording, out), str(out), "already holds a run", "--overwrite")
    assert (out / "manifest.json").read_text() == before  # untouched
    # A folder holding only detections.csv is a run too.
    partial = tmp_path / "partial"
    partial.mkdir()
    (partial / "detections.csv").write_text("frame\n")
    assert_one_line_error(survey(lab_recording, partial), "already holds a run")

    again = survey(lab_recording, out, "--overwrite")  # --no-rerun: the old recording must not stay
    assert again.exit_code == 0, again.output
    assert not (out / "recording.rrd").exists() and not (out / "review.rbl").exists()
    assert (out / "notes.txt").read_text() == "my notes"  # not a run file: the user's
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "complete" and manifest["frames"] == 6


def test_overwrite_keeps_the_earlier_run_when_the_input_cannot_open(lab_recording, tmp_path):
    out = tmp_path / "run"
    assert survey(lab_recording, out, "--max-frames", "1").exit_code == 0
    assert_one_line_error(survey(tmp_path / "missing.db3", out, "--overwrite"), "not found")
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"


# ---------------------------------------------------------------- no empty folders


def test_failed_survey_leaves_no_empty_folder(lab_recording, tmp_path):
    out = tmp_path / "runs" / "row1"
    assert_one_line_error(survey(tmp_path / "nothing.db3", out), "not found")  # bad input
    assert not out.exists() and not (tmp_path / "runs").exists()
    fake = tmp_path / "notes.db3"
    fake.write_bytes(b"these are my field notes, not a recording\n" * 100)
    assert_one_line_error(survey(fake, out), str(fake))  # not a recording
    assert not (tmp_path / "runs").exists()
    assert_one_line_error(survey(lab_recording, out, "-p", "nope"), "unknown profile")  # bad profile
    assert not (tmp_path / "runs").exists()
    # A folder that was there before is kept, empty or not.
    mine = tmp_path / "mine"
    mine.mkdir()
    assert_one_line_error(survey(tmp_path / "nothing.db3", mine), "not found")
    assert mine.is_dir()


def test_failed_survey_with_a_missing_model_leaves_no_folder(lab_recording, tmp_path, monkeypatch):
    profiles = tmp_path / "profiles"
    profiles.mkdir()
    monkeypatch.setenv("FIELDSIZE_PROFILE_PATH", str(profiles))
    (profiles / "m.yaml").write_text(
        "detector: {name: onnx-yolo, options: {model: /nonexistent/model.onnx}}\n"
        "sampler: {name: kmeans-planar}\nsizer: {name: depth-contour}\n"
    )
    out = tmp_path / "run"
    assert_one_line_error(survey(lab_recording, out, "-p", "m"), "detector.options.model")
    assert not out.exists()
