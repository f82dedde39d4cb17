"""The README's calibration walkthrough and its small problems (issue 11): one-distance synthetic walls,
depth-quality refusing a recording through several distances, implausible numbers refused in one line, the
mount's pitch and roll in words, synth's write errors in one line, a recording's own duration, and the
set-up script waiting for a busy apt lock."""

from __future__ import annotations

import importlib
import json
import math
import os
import stat
import subprocess
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from fieldsize import synth
from fieldsize.calibrate.depth_quality import check_depth_quality
from fieldsize.calibrate.distance import parse_input
from fieldsize.calibrate.mount import check_mount
from fieldsize.cli.app import app
from fieldsize.errors import ConfigError, SourceError
from fieldsize.sources import open_source
from fieldsize.types import CameraIntrinsics, Frame

REPO = Path(__file__).resolve().parents[1]
SMALL = ["--size", "320x240"]


def _frames(recording: Path) -> list[Frame]:
    with open_source(str(recording)) as source:
        return list(source)


def _planes(recording: Path) -> list[dict]:
    doc = json.loads(recording.with_suffix(".scene.json").read_text(encoding="utf-8"))
    return [entry["plane"] for entry in doc["per_frame"]]


def _one_error_line(output: str) -> str:
    lines = [line for line in output.splitlines() if line.strip()]
    assert len(lines) == 1, output
    assert lines[0].startswith("error: "), output
    assert "Traceback" not in output
    return lines[0]


@pytest.fixture(scope="module")
def all_distances(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The default wall's first seven poses: 400-2000 mm, facing the camera (as `synth wall` begins)."""
    return synth.generate("wall", tmp_path_factory.mktemp("all") / "all.db3", frames=7, seed=5,
                          width=320, height=240).recording


@pytest.fixture(scope="module")
def one_distance(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`fieldsize synth wall --distance-mm 1000 --frames 4 --size 320x240`, through the CLI."""
    out = tmp_path_factory.mktemp("one") / "wall_1000.db3"
    result = CliRunner().invoke(app, ["synth", "wall", "--out", str(out), "--distance-mm", "1000", "--frames", "4",
                                      *SMALL])
    assert result.exit_code == 0, result.output
    return out


# --- 1. one-distance (and one-tilt) wall recordings -------------------------------------------------------


def test_synth_wall_at_one_distance_holds_one_distance(one_distance: Path) -> None:
    planes = _planes(one_distance)
    assert len(planes) == 4
    assert [p["z_on_axis_mm"] for p in planes] == pytest.approx([1000.0] * 4)
    assert [p["tilt_deg"] for p in planes] == pytest.approx([0.0] * 4)  # facing the camera by default
    measured = [_plane_distance(f) for f in _frames(one_distance)]
    assert max(measured) - min(measured) < 10.0 and np.mean(measured) == pytest.approx(1000.0, abs=10.0)


def _plane_distance(frame: Frame) -> float:
    from fieldsize.calibrate.depth_quality import frame_metrics

    return frame_metrics(frame)["distance_mm"]


def test_synth_wall_at_one_distance_and_tilt(tmp_path: Path) -> None:
    out = tmp_path / "tilted.db3"
    result = CliRunner().invoke(app, ["synth", "wall", "--out", str(out), "--distance-mm", "800", "--tilt-deg", "15",
                                      "--frames", "2", *SMALL])
    assert result.exit_code == 0, result.output
    planes = _planes(out)
    assert [p["z_on_axis_mm"] for p in planes] == pytest.approx([800.0, 800.0])
    assert [p["tilt_deg"] for p in planes] == pytest.approx([15.0, 15.0])


def test_wall_targets_only_for_the_wall(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="only the 'wall'"):
        synth.generate("lab", tmp_path / "lab.db3", frames=1, width=320, height=240, distances_mm=(1000.0,))
    assert not (tmp_path / "lab.db3").exists()


# --- 2. depth-quality on a recording through several distances -------------------------------------------


def test_depth_quality_refuses_a_recording_whose_distance_varies(all_distances: Path) -> None:
    result = CliRunner().invoke(app, ["calibrate", "depth-quality", str(all_distances), "--distance-mm", "1000"])
    assert result.exit_code == 1, result.output
    line = _one_error_line(result.output)
    assert "distance varies" in line and "--distance-mm" in line
    with pytest.raises(SourceError, match="varies"):
        check_depth_quality(_frames(all_distances), 1000.0, "all")


def test_depth_quality_passes_a_one_distance_recording(one_distance: Path, tmp_path: Path) -> None:
    report = tmp_path / "dq.json"
    result = CliRunner().invoke(app, ["calibrate", "depth-quality", str(one_distance), "--distance-mm", "1000",
                                      "--report", str(report)])
    assert result.exit_code == 0, result.output
    doc = json.loads(report.read_text(encoding="utf-8"))
    assert doc["status"] == "pass", doc
    assert doc["details"]["frames"] == 4


# --- 3. implausible numbers refused in one line ------------------------------------------------------------


@pytest.mark.parametrize("value", ["-1000", "0", "50", "1e9", "nan"])
def test_depth_quality_refuses_an_implausible_distance(all_distances: Path, value: str) -> None:
    result = CliRunner().invoke(app, ["calibrate", "depth-quality", str(all_distances), "--distance-mm", value,
                                      "--max-frames", "1"])
    assert result.exit_code == 1, result.output
    assert "--distance-mm" in _one_error_line(result.output)
    with pytest.raises(ConfigError):
        check_depth_quality([], float(value), "x")


def test_distance_refuses_an_implausible_known_distance(all_distances: Path) -> None:
    with pytest.raises(ConfigError, match="100-20000 mm"):
        parse_input("wall.db3:-500")
    assert parse_input("wall.db3:500") == ("wall.db3", 500.0)
    result = CliRunner().invoke(app, ["calibrate", "distance", f"{all_distances}:-1000"])
    assert result.exit_code == 1, result.output
    assert "-1000" in _one_error_line(result.output)


@pytest.mark.parametrize("args", [["--distance-mm", "-1000"], ["--distance-mm", "100000"], ["--tilt-deg", "95"],
                                  ["--tilt-deg", "-90"]])
def test_synth_wall_refuses_implausible_targets(tmp_path: Path, args: list[str]) -> None:
    out = tmp_path / "bad.db3"
    result = CliRunner().invoke(app, ["synth", "wall", "--out", str(out), "--frames", "1", *SMALL, *args])
    assert result.exit_code == 1, result.output
    assert "wall" in _one_error_line(result.output)
    assert not out.exists() and not out.with_suffix(".truth.csv").exists()


# --- 4. the mount's pitch and roll in words -----------------------------------------------------------------


def _ground_frame(height: float, pitch_deg: float, roll_deg: float, seed: int = 0, noise: float = 1.0) -> Frame:
    """A camera above flat ground, depth by ray casting plus `noise` x D435-like noise (pitch > 0 looks up)."""
    intr = CameraIntrinsics(640, 480, 615.0, 615.0, 320.0, 240.0)
    p, r = math.radians(pitch_deg), math.radians(roll_deg)
    up = np.array([-math.sin(r) * math.cos(p), -math.cos(r) * math.cos(p), math.sin(p)])
    v, u = np.mgrid[0:480, 0:640]
    rays = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones(u.shape)], axis=-1)
    toward = rays @ up
    with np.errstate(divide="ignore"):
        z = np.where(toward < -1e-3, -height / toward, 0.0)
    rng = np.random.default_rng(seed)
    z = np.where((z > 0) & (z < 6000), z + noise * rng.normal(0, 1, z.shape) * z**2 * 0.08 / (385.0 * 50.0), 0.0)
    return Frame(0, 0.0, np.zeros((480, 640, 3), np.uint8), np.rint(z).astype(np.uint16), 0.001, intr)


def _note(report, name: str) -> str:  # type: ignore[no-untyped-def]
    return next(m.note for m in report.metrics if m.name == name)


def test_mount_says_a_camera_looking_down_looks_down() -> None:
    report, mount = check_mount([_ground_frame(800.0, -15.0, 2.0)], "down")
    assert mount is not None and mount.pitch_deg == pytest.approx(-15.0, abs=0.5)
    pitch = _note(report, "pitch_deg")
    assert "down" in pitch and "below the horizon" in pitch and "above" not in pitch, pitch
    roll = _note(report, "roll_deg")
    assert "right side down" in roll and "below the horizon" in roll, roll


def test_mount_says_a_camera_looking_up_looks_up() -> None:
    # Looking up, the ground is seen only far off, where a D435 is noisy: the wording is what is tested here.
    report, mount = check_mount([_ground_frame(1000.0, 5.0, -3.0, noise=0.0)], "up")
    assert mount is not None and mount.pitch_deg == pytest.approx(5.0, abs=0.5)
    pitch = _note(report, "pitch_deg")
    assert "looks up" in pitch and "above the horizon" in pitch and "below" not in pitch, pitch
    roll = _note(report, "roll_deg")
    assert "left side down" in roll, roll


# --- 5. synth's write errors in one line --------------------------------------------------------------------


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root writes into read-only folders")
def test_synth_into_a_read_only_folder_is_one_line(tmp_path: Path) -> None:
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        result = CliRunner().invoke(app, ["synth", "wall", "--out", str(folder / "w.db3"), "--frames", "1", *SMALL])
    finally:
        folder.chmod(stat.S_IRWXU)
    assert result.exit_code == 1, result.output
    assert "cannot write" in _one_error_line(result.output)


def test_synth_permission_denied_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """What a read-only folder raises (also for root, who can write anywhere): PermissionError on the first file."""
    generate_module = importlib.import_module("fieldsize.synth.generate")  # the package's `generate` is the function

    def refuse(path: Path) -> None:
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(generate_module, "TruthWriter", refuse)
    result = CliRunner().invoke(app, ["synth", "wall", "--out", str(tmp_path / "w.db3"), "--frames", "1", *SMALL])
    assert result.exit_code == 1, result.output
    line = _one_error_line(result.output)
    assert "cannot write" in line and "Permission denied" in line and "w.truth.csv" in line


def test_synth_under_a_file_is_one_line(tmp_path: Path) -> None:
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("x", encoding="utf-8")
    result = CliRunner().invoke(app, ["synth", "wall", "--out", str(blocker / "w.db3"), "--frames", "1", *SMALL])
    assert result.exit_code == 1, result.output
    assert "cannot write" in _one_error_line(result.output)


# --- 6. a recording's own duration ----------------------------------------------------------------------------


def test_duration_is_the_recordings_own(all_distances: Path) -> None:
    with open_source(str(all_distances)) as source:
        duration = source.info["duration_s"]
        stamps = [frame.timestamp_s for frame in source.frames()]
    assert len(stamps) == 7
    assert duration == pytest.approx(stamps[-1] - stamps[0], abs=1e-3)
    assert duration == pytest.approx(6 / 30, abs=1e-3)  # (frames - 1) / fps, whatever the time taken to write


def test_manifest_holds_the_recordings_duration(tmp_path: Path) -> None:
    from fieldsize.survey import survey

    recording = synth.generate("lab", tmp_path / "lab.db3", frames=3, seed=1, width=320, height=240).recording
    _, outputs = survey(str(recording), "tomato-d435", tmp_path / "run", rerun=False)
    manifest = json.loads(outputs.manifest.read_text(encoding="utf-8"))
    assert manifest["source"]["duration_s"] == pytest.approx(2 / 30, abs=1e-3)


# --- 7. the set-up script and a busy apt lock ------------------------------------------------------------------


def test_setup_script_waits_for_the_apt_lock() -> None:
    text = (REPO / "scripts" / "setup.sh").read_text(encoding="utf-8")
    assert "DPkg::Lock::Timeout" in text
    assert "Run by hand" in text


def _fake_bin(tmp_path: Path, libusb: bool) -> tuple[Path, Path, dict[str, str]]:
    """Stand-ins for ldconfig, apt-get (always refused: a held lock), id, sleep and the venv's programs."""
    bin_dir, venv, calls = tmp_path / "bin", tmp_path / "venv", tmp_path / "apt-calls"
    (venv / "bin").mkdir(parents=True)
    bin_dir.mkdir()
    scripts = {
        bin_dir / "ldconfig": f"echo '{'libusb-1.0.so.0 (libc6,x86-64) => /lib/libusb-1.0.so.0' if libusb else ''}'",
        bin_dir / "apt-get": f'echo "$@" >> {calls}; echo "E: Could not get lock /var/lib/dpkg/lock-frontend" >&2; '
                             "exit 100",
        bin_dir / "id": "echo 0",
        bin_dir / "sleep": "exit 0",
        venv / "bin" / "python": "exit 0",
        venv / "bin" / "fieldsize": "echo fieldsize 0",
    }
    for path, body in scripts.items():
        path.write_text(f"#!/bin/sh\n{body}\n", encoding="utf-8")
        path.chmod(0o755)
    env = {**os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}", "VENV": str(venv)}
    return calls, venv, env


def test_setup_script_retries_a_busy_apt_lock_and_says_what_to_run(tmp_path: Path) -> None:
    calls, _, env = _fake_bin(tmp_path, libusb=False)
    done = subprocess.run(["bash", str(REPO / "scripts" / "setup.sh")], env=env, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 1, done.stdout + done.stderr
    tried = calls.read_text(encoding="utf-8").splitlines()
    assert len(tried) == 3 and all("DPkg::Lock::Timeout=120" in t and "update" in t for t in tried), tried
    assert "sudo apt-get install -y libusb-1.0-0" in done.stderr and "Run by hand" in done.stderr


def test_setup_script_skips_apt_when_libusb_is_there(tmp_path: Path) -> None:
    calls, _, env = _fake_bin(tmp_path, libusb=True)
    done = subprocess.run(["bash", str(REPO / "scripts" / "setup.sh")], env=env, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr
    assert not calls.exists() and "set-up done" in done.stdout


# --- 8. the README's mass coefficients are the profiles' ----------------------------------------------------------


def test_readme_states_each_profiles_mass_coefficient() -> None:
    import re

    import yaml

    readme = (REPO / "README.md").read_text(encoding="utf-8")
    paragraph = readme[readme.index("Fruit mass:"):].split("\n\n")[0].replace("\n", " ")
    stated = {name: float(k) for k, names in re.findall(r"(\d+(?:\.\d+)?) for \w+ \(([^)]*)\)", paragraph)
              for name in re.findall(r"`([\w-]+)`", names)}
    for path in sorted((REPO / "plugins" / "fieldsize_builtin" / "profiles").glob("*.yaml")):
        profile = yaml.safe_load(path.read_text(encoding="utf-8"))
        name = profile.get("name", path.stem)
        if profile.get("mass"):
            assert stated.get(name) == float(profile["mass"]["k"]), (name, stated, paragraph)
        else:
            assert f"`{name}` has no mass model" in paragraph or name not in stated, (name, paragraph)
