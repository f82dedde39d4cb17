"""The catalogue of bad inputs (issue 12): every case goes through the CLI in-process and must end with a
non-zero exit and one `error:` line naming the problem (or, for what an export leaves out, exit 0 and one
`warning:` line), no traceback, no text of a file that is not a fieldsize file, and nothing already
measured lost: every file that was there before the command (an earlier run in `--out`, the runs an export
reads, a calibration file) is there after it, byte for byte. A survey that fails after measuring some
frames keeps them in its new run folder.

Each case builds its inputs in its own folder from small synthetic frames (64x48); the few shared inputs
(an earlier run, RealSense recordings) are made once per module.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from conftest import make_intrinsics
from fieldsize.cli.app import app
from fieldsize.sinks.fruits_csv import COLUMNS as FRUIT_COLUMNS

runner = CliRunner()

W, H = 64, 48
CAMERA = {"width": W, "height": H, "fx": 60.0, "fy": 60.0, "cx": 31.5, "cy": 23.5}
SECRET = "s3cr3t-Hash-never-printed"
SHADOW_LIKE = f"root:{SECRET}:20228:0:99999:7:::\ndaemon:*:20228:0:99999:7:::\n"
PASSWD_LIKE = f"root:x:0:0:{SECRET}:/root:/bin/bash\n"

PROFILE = {
    "name": "catalogue",
    "detector": {
        "name": "color",
        "options": {"class_name": "fruit", "ranges": [{"hue_deg": [330, 30], "saturation": [0.4, 1.0],
                                                       "value": [0.15, 1.0]}], "min_area_px": 5},
    },
    "sampler": {"name": "bbox-median"},
    "sizer": {"name": "bbox-thin-lens"},
    "recording": {"rerun": False},
}


def profile_text(**changes: object) -> str:
    data = json.loads(json.dumps(PROFILE))
    for path, value in changes.items():
        *parents, leaf = path.split("__")
        node = data
        for key in parents:
            node = node.setdefault(key, {})
        if value is None:
            node.pop(leaf, None)
        else:
            node[leaf] = value
    return yaml.safe_dump(data, sort_keys=False)


def deep_yaml(key: str) -> str:
    return f"{key}: " + "[" * 100_000 + "]" * 100_000 + "\n"


def huge_png() -> bytes:
    """A PNG whose header claims 100000 x 100000 pixels (over OpenCV's limit); its data is a few bytes."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", 100_000, 100_000, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(b"\0" * 16)) + chunk(b"IEND", b"")


def write_folder(folder: Path, frames: int = 3, depth_mm: int = 800, **camera: object) -> Path:
    """color/ and depth/ frames of a red disc at 0.76 m on a wall at `depth_mm`, and camera.yaml."""
    (folder / "color").mkdir(parents=True, exist_ok=True)
    (folder / "depth").mkdir(exist_ok=True)
    for i in range(frames):
        image = np.full((H, W, 3), 120, np.uint8)
        cv2.circle(image, (W // 2, H // 2), 8, (30, 30, 220), -1)
        cv2.imwrite(str(folder / "color" / f"{i:06d}.png"), image)
        depth = np.full((H, W), depth_mm, np.uint16)
        cv2.circle(depth, (W // 2, H // 2), 8, int(depth_mm * 0.95), -1)
        cv2.imwrite(str(folder / "depth" / f"{i:06d}.png"), depth)
    (folder / "camera.yaml").write_text(yaml.safe_dump({"color": dict(CAMERA), **camera}))
    return folder


def write_recording(path: Path, times_s: list[float], depth_mm: int = 800) -> Path:
    from fieldsize.sources.rs_writer import RealSenseWriter
    from fieldsize.types import Extrinsics

    intr = make_intrinsics(W, H, 60.0)
    with RealSenseWriter(path, intr, intr, Extrinsics.identity()) as writer:
        for t in times_s:
            writer.write(np.full((H, W, 3), 100, np.uint8), np.full((H, W), depth_mm, np.uint16), t)
    return path


def write_fruit_run(folder: Path, widths: list[float], status: str = "complete") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "fruits.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(FRUIT_COLUMNS)
        for i, width in enumerate(widths):
            w.writerow([i, "tomato", 10, 1, 0, 9, 0, 0, 700, f"{width * 0.9:.2f}", f"{width:.2f}", "1.00", "1.00",
                        "60.0", "", i, "", "", ""])
    (folder / "manifest.json").write_text(json.dumps({"status": status}))
    return folder


def constant_yolox(path: Path, value: float) -> Path:
    """A YOLOX-shaped ONNX model (64x64 input, one class) whose every output is `value`."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    out = np.full((1, 64 + 16 + 4, 6), value, np.float32)
    node = helper.make_node("Constant", [], ["output"], value=numpy_helper.from_array(out))
    graph = helper.make_graph([node], "constant", [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 64, 64])],
                              [helper.make_tensor_value_info("output", TensorProto.FLOAT, list(out.shape))])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.save(model, str(path))
    return path


# ---------------------------------------------------------------- what every case shares


@dataclass
class World:
    """Inputs made once: a good folder and profile, an earlier run, RealSense recordings."""

    root: Path
    folder: Path
    profile: Path
    earlier: Path
    recording: Path
    backwards: Path
    far: Path


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> World:
    root = tmp_path_factory.mktemp("catalogue")
    folder = write_folder(root / "good")
    profile = root / "good.yaml"
    profile.write_text(profile_text())
    earlier = root / "earlier"
    result = runner.invoke(app, ["survey", str(folder), "-p", str(profile), "--out", str(earlier), "-q"])
    assert result.exit_code == 0, result.output
    with pytest.MonkeyPatch.context() as mp:  # pyrealsense2 writes into $HOME
        mp.setenv("HOME", str(root))
        recording = write_recording(root / "good.db3", [0.0, 0.033, 0.066, 0.1])
        backwards = write_recording(root / "backwards.db3", [0.0, 0.033, 0.02, 0.1])
        far = write_recording(root / "far.db3", [0.0, 0.033, 0.066, 0.1], depth_mm=900)
    return World(root, folder, profile, earlier, recording, backwards, far)


@dataclass
class Workspace:
    """One case's folder; `out` is a copy of the earlier run (surveyed into with --overwrite)."""

    world: World
    root: Path
    fresh_out: bool = False

    @property
    def out(self) -> Path:
        out = self.root / ("new" if self.fresh_out else "earlier")
        if not self.fresh_out and not out.exists():
            shutil.copytree(self.world.earlier, out)
        return out

    def write(self, name: str, content: str | bytes) -> Path:
        path = self.root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content, encoding="utf-8")
        return path

    def survey(self, input_path: Path | str, profile: Path | str | None = None, *extra: str) -> list[str]:
        return ["survey", str(input_path), "-p", str(profile or self.world.profile), "--out", str(self.out),
                "--overwrite", "-q", *extra]

    def folder(self, frames: int = 3, **camera: object) -> Path:
        return write_folder(self.root / "in", frames, **camera)


Build = Callable[[Workspace], list[str]]


@dataclass(frozen=True)
class Case:
    id: str
    build: Build
    fragments: tuple[str, ...]
    expect: str = "error"  # or "warning": the command goes on and says what it left out
    mid_run: bool = False  # fails after measuring frames: they must be kept in the new run
    in_run: bool = False  # fails at the first frame, once the input is open (an earlier run is replaced by then)
    marks: tuple = field(default_factory=tuple)


def case(id: str, build: Build, *fragments: str, **kw: object) -> Case:
    return Case(id, build, fragments, **kw)  # type: ignore[arg-type]


# ---------------------------------------------------------------- builders


def with_profile(content: str | bytes) -> Build:
    return lambda ws: ws.survey(ws.world.folder, ws.write("p.yaml", content))


def with_set(*settings: str) -> Build:
    return lambda ws: ws.survey(ws.world.folder, None, *[a for s in settings for a in ("--set", s)])


def with_camera(text: str | bytes | None = None, files: dict[str, str | bytes] | None = None, **camera: object) -> Build:
    def build(ws: Workspace) -> list[str]:
        folder = ws.folder(**camera)
        if text is not None:
            ws.write("in/camera.yaml", text)
        for name, content in (files or {}).items():
            ws.write(f"in/{name}", content)
        return ws.survey(folder)

    return build


def with_timestamps(content: str | bytes, name: str = "timestamps.txt") -> Build:
    return with_camera(files={name: content} if content is not None else {}, timestamps=name)


def with_calibration(content: str | bytes | None) -> Build:
    """A profile refusing to survey without the calibration file `content` (None: a folder in its place)."""

    def build(ws: Workspace) -> list[str]:
        calibration = ws.root / "calibration.yaml"
        calibration.mkdir() if content is None else ws.write(calibration.name, content)
        return ws.survey(ws.world.folder, ws.write("p.yaml", profile_text(
            calibration={"file": str(calibration), "on_problem": "refuse"})))

    return build


def with_onnx_output(value: float) -> Build:
    def build(ws: Workspace) -> list[str]:
        model = constant_yolox(ws.root / "model.onnx", value)
        return ws.survey(ws.world.folder, ws.write("p.yaml", profile_text(
            detector={"name": "onnx-yolox", "options": {"model": str(model), "class_names": ["fruit"]}})))

    return build


def with_recording(content: bytes | None = None, name: str = "r.db3", *, use: str | None = None) -> Build:
    def build(ws: Workspace) -> list[str]:
        if use is not None:
            return ws.survey(getattr(ws.world, use))
        return ws.survey(ws.write(name, content or b""))

    return build


def truncated_recording(ws: Workspace) -> list[str]:
    data = ws.world.recording.read_bytes()
    return ws.survey(ws.write("cut.db3", data[: len(data) // 2]))


def with_run(edit: Callable[[Path], None] | None = None, *extra: str, widths: list[float] | None = None) -> Build:
    def build(ws: Workspace) -> list[str]:
        run = write_fruit_run(ws.root / "run", widths or [52, 55, 58, 61, 64, 66, 70])
        if edit is not None:
            edit(run)
        return ["export", str(run), "--out", str(ws.root / "export.csv"), "--bands", "50,60,70", *extra]

    return build


def with_reference(content: str | bytes | None) -> Build:
    def build(ws: Workspace) -> list[str]:
        reference = ws.root / "reference" if content is None else ws.write("reference.csv", content)
        reference.mkdir(exist_ok=True) if content is None else None
        return with_run(None, "--reference", str(reference))(ws)

    return build


def writes(name: str, content: str | bytes) -> Callable[[Path], None]:
    def edit(run: Path) -> None:
        path = run / name
        path.write_bytes(content) if isinstance(content, bytes) else path.write_text(content)

    return edit


def cut_last_row(run: Path) -> None:
    path = run / "fruits.csv"
    data = path.read_bytes()
    path.write_bytes(data[: data.rindex(b"\r\n", 0, len(data) - 2) + 3])  # the last row's first character


def with_distance(*specs: str, save: str | bytes | None = None) -> Build:
    def build(ws: Workspace) -> list[str]:
        args = ["calibrate", "distance", *[s.format(good=ws.world.recording, far=ws.world.far) for s in specs]]
        if save is not None:
            args += ["--save", str(ws.write("calibration.yaml", save))]
        return args

    return build


def with_expected(content: str | bytes) -> Build:
    return lambda ws: ["calibrate", "intrinsics", str(ws.world.folder), "--expected",
                       str(ws.write("expected.yaml", content))]


def unreadable_profile(ws: Workspace) -> list[str]:
    path = ws.write("p.yaml", profile_text())
    path.chmod(0)
    return ws.survey(ws.world.folder, path)


NOT_ROOT = (pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root reads any file"),)
NON_UTF8 = b"name: x\n\xff\xfe\x00 detector\n"

CASES = [
    # ---- profiles
    case("profile-shadow-file", with_profile(SHADOW_LIKE), "not a fieldsize profile"),
    case("profile-passwd-file", with_profile(PASSWD_LIKE), "must be a YAML mapping"),
    case("profile-not-utf8", with_profile(NON_UTF8), "not UTF-8"),
    case("profile-deep-nesting", with_profile(deep_yaml("detector")), "nested more than 100 levels"),
    case("profile-duplicate-key", with_profile(profile_text() + "sizer: {name: depth-contour}\n"),
         "duplicate key 'sizer'", "line"),
    case("profile-malformed-yaml", with_profile("detector: [unclosed\n"), "malformed YAML at line"),
    case("profile-a-list", with_profile("- detector\n- sampler\n"), "must be a YAML mapping"),
    case("profile-unknown-section", with_profile(profile_text(detectr={"name": "color"})), "detectr: unknown option"),
    case("profile-wrong-type", with_profile(profile_text(detector__options__min_area_px="many")),
         "detector.options.min_area_px"),
    case("profile-unknown-option", with_profile(profile_text(detector__options__colour=1)),
         "detector.options.colour"),
    case("profile-unknown-plugin", with_profile(profile_text(detector={"name": "laser-tape"})), "laser-tape"),
    case("profile-missing-sizer", with_profile(profile_text(sizer=None)), "sizer: Field required"),
    case("profile-recording-option", with_profile(profile_text(recording__jpeg_quality=5)), "recording.jpeg_quality"),
    case("profile-is-a-folder", lambda ws: ws.survey(ws.world.folder, ws.root), "profile file not found"),
    case("profile-missing-file", lambda ws: ws.survey(ws.world.folder, ws.root / "none.yaml"), "profile file not found"),
    case("profile-unknown-name", lambda ws: ws.survey(ws.world.folder, "no-such-profile"), "unknown profile"),
    case("profile-unreadable", unreadable_profile, "cannot read profile", marks=NOT_ROOT),
    case("model-missing", with_profile(profile_text(detector={"name": "onnx-yolox", "options": {"model": "none.onnx"}})),
         "detector.options.model", "none.onnx"),
    case("model-not-onnx", lambda ws: with_profile(profile_text(detector={"name": "onnx-yolox", "options": {
        "model": str(ws.write("junk.onnx", b"\x00junk" * 20))}}))(ws), "detector.options.model"),
    case("model-outputs-nan", with_onnx_output(float("nan")), "model.onnx", "NaN", in_run=True),
    case("model-outputs-inf", with_onnx_output(float("inf")), "model.onnx", "infinite", in_run=True),
    case("calibration-duplicate-key", with_calibration("created: 2026-01-01\ncreated: 2026-01-02\n"),
         "duplicate key 'created'"),
    case("calibration-not-utf8", with_calibration(b"checks: {}\n\xff\n"), "not UTF-8"),
    case("calibration-shadow-file", with_calibration(SHADOW_LIKE), "not a fieldsize calibration file"),
    case("calibration-deep-nesting", with_calibration(deep_yaml("checks")), "nested more than 100 levels"),
    case("calibration-is-a-folder", with_calibration(None), "calibration file not found"),
    # ---- --set
    case("set-without-equals", with_set("detector.options.min_area_px"), "expected PATH=VALUE"),
    case("set-empty-path", with_set("=3"), "expected PATH=VALUE"),
    case("set-bad-yaml", with_set("detector.options=[1"), "--set detector.options", "not valid YAML"),
    case("set-duplicate-key", with_set("detector.options={a: 1, a: 2}"), "duplicate key 'a'"),
    case("set-into-a-value", with_set("detector.name.x=1"), "detector.name is a str"),
    case("set-out-of-range", with_set("recording.jpeg_quality=5"), "recording.jpeg_quality"),
    case("set-unknown-option", with_set("sampler.options.nope=1"), "sampler.options.nope"),
    # ---- folder input: timestamps
    case("timestamps-nan", with_timestamps("0\nnan\n0.2\n"), "timestamps.txt line 2", "finite"),
    case("timestamps-inf", with_timestamps("0\n0.1\ninf\n"), "timestamps.txt line 3", "finite"),
    case("timestamps-backwards", with_timestamps("0\n0.2\n0.1\n"), "timestamps.txt line 3", "not after"),
    case("timestamps-repeated", with_timestamps("0\n0.1\n0.1\n"), "timestamps.txt line 3", "not after"),
    case("timestamps-not-numbers", with_timestamps(PASSWD_LIKE * 3), "line 1: not a time in seconds"),
    case("timestamps-etc-passwd", with_timestamps(None, name=str(Path("/etc/passwd"))), "/etc/passwd line 1",
         marks=(pytest.mark.skipif(not Path("/etc/passwd").is_file(), reason="no /etc/passwd"),)),
    case("timestamps-missing", with_timestamps(None), "timestamps file not found"),
    case("timestamps-too-few", with_timestamps("0\n0.1\n"), "holds 2 timestamps for 3 frames"),
    case("timestamps-not-utf8", with_timestamps(b"0\n\xff\n"), "not UTF-8"),
    case("timestamps-a-folder", lambda ws: with_timestamps(None, name="times")(ws) if (ws.root / "in" / "times").mkdir(
        parents=True) is None else [], "is a folder"),
    # ---- folder input: camera.yaml and images
    case("camera-not-utf8", with_camera(b"color: {width: 64}\n\xff: 1\n"), "camera.yaml", "not UTF-8"),
    case("camera-deep-nesting", with_camera(deep_yaml("color")), "camera.yaml", "nested more than 100 levels"),
    case("camera-duplicate-key", with_camera(yaml.safe_dump({"color": CAMERA}) + "mirror: true\nmirror: false\n"),
         "duplicate key 'mirror'"),
    case("camera-a-list", with_camera("- color\n- depth\n"), "expected a mapping"),
    case("camera-shadow-file", with_camera(SHADOW_LIKE), "not a camera.yaml"),
    case("camera-wrong-type", with_camera(yaml.safe_dump({"color": {**CAMERA, "fx": "wide"}})), "color.fx"),
    case("camera-unknown-key", with_camera(yaml.safe_dump({"color": CAMERA, "colour_gain": 2})), "colour_gain"),
    case("camera-malformed", with_camera("color: {width: 64, height: [48\n"), "is not valid YAML (line"),
    case("depth-scale-metres-for-mm", with_camera(depth_scale=1), "depth_scale 1 ", "median depth", "0.001"),
    case("depth-scale-micrometres", with_camera(depth_scale=1e-6), "depth_scale 1e-06", "unit is probably mixed up"),
    case("depth-scale-negative", with_camera(depth_scale=-0.001), "depth_scale"),
    case("png-over-pixel-limit-first", with_camera(files={"color/000000.png": huge_png()}), "000000.png",
         "more pixels than OpenCV reads", in_run=True),
    case("png-over-pixel-limit-mid-run", with_camera(files={"color/000001.png": huge_png()}), "000001.png",
         "more pixels than OpenCV reads", mid_run=True),
    case("colour-image-corrupt", with_camera(files={"color/000000.png": b"\x89PNG not really"}),
         "cannot read colour image", in_run=True),
    case("depth-image-8-bit", with_camera(files={"depth/000000.png": cv2.imencode(".png", np.zeros((H, W), np.uint8))[1]
                                                  .tobytes()}), "1-channel 16-bit PNG"),
    case("colour-without-depth", with_camera(files={"color/000009.png": cv2.imencode(".png", np.zeros((H, W, 3),
                                                                                                    np.uint8))[1].tobytes()}),
         "mismatched pairs"),
    case("folder-without-frames", lambda ws: ws.survey(ws.write("empty/camera.yaml", yaml.safe_dump({"color": CAMERA}))
                                                       .parent), "no frames in"),
    case("folder-missing", lambda ws: ws.survey(ws.root / "nowhere"), "nowhere"),
    case("depth-size-mismatch", with_camera(files={"depth/000000.png": cv2.imencode(".png", np.full((24, 32), 800,
                                                                                                    np.uint16))[1].tobytes()}),
         "000000.png is 32x24", in_run=True),
    case("depth-image-corrupt", with_camera(files={"depth/000000.png": b"\x89PNG cut"}), "cannot read depth image"),
    case("out-is-a-file", lambda ws: [*ws.survey(ws.world.folder)[:4], "--out", str(ws.write("out.txt", "notes")),
                                      "-q"], "cannot create output folder"),
    # ---- RealSense recordings
    case("recording-truncated", truncated_recording, "truncated"),
    case("recording-not-sqlite", with_recording(b"hello, not a database\n" * 10), "not a RealSense recording"),
    case("recording-empty-file", with_recording(b""), "not a RealSense recording"),
    case("bag-without-header", with_recording(b"\x00" * 200, name="r.bag"), "no ROS bag header"),
    case("recording-clock-backwards", with_recording(use="backwards"), "frame 2's time", "not after frame 1",
         mid_run=True),
    case("recording-a-folder", lambda ws: ws.survey(ws.root / "x.db3") if (ws.root / "x.db3").mkdir() is None else [],
         "x.db3"),
    # ---- export
    case("manifest-json-array", with_run(writes("manifest.json", "[1, 2]")), "not a JSON object"),
    case("manifest-not-json", with_run(writes("manifest.json", "{status: ")), "unreadable manifest"),
    case("manifest-not-utf8", with_run(writes("manifest.json", b'{"status": "\xff"}')), "not UTF-8"),
    case("manifest-deep-nesting", with_run(writes("manifest.json", "[" * 100_000 + "]" * 100_000)), "manifest"),
    case("fruits-csv-binary", with_run(writes("fruits.csv", b"\x7fELF\x02\x01\x01\x00" * 50)), "fruits.csv"),
    case("fruits-csv-other-header", with_run(writes("fruits.csv", PASSWD_LIKE)), "not a fieldsize fruits CSV"),
    case("run-folder-missing", lambda ws: ["export", str(ws.root / "none"), "--out", str(ws.root / "e.csv"),
                                           "--bands", "50,60"], "run folder not found"),
    case("run-folder-without-csv", lambda ws: ["export", str(ws.write("r/manifest.json", "{}").parent), "--out",
                                               str(ws.root / "e.csv"), "--bands", "50,60"], "neither fruits.csv"),
    case("export-out-suffix", with_run(None, "--out", "sizes.txt"), "give a .csv, .json, .png or .svg file"),
    case("export-bands-not-numbers", with_run(None, "--bands", "abc"), "--bands"),
    case("reference-binary", with_reference(b"\x7fELF\x02\x01\xd0\xff" * 100), "--reference", "not UTF-8"),
    case("reference-passwd-file", with_reference(PASSWD_LIKE), "--reference", "not a reference CSV"),
    case("reference-not-a-number", with_reference(f"width_mm\n55\n{SECRET}\n"), "line 3: width_mm is not a number"),
    case("reference-a-folder", with_reference(None), "--reference", "is a folder"),
    case("reference-nul-bytes", with_reference(b"width_mm\n55\x00\n"), "--reference", "line 2: width_mm is not a number"),
    case("fruits-csv-cut-mid-row", with_run(cut_last_row), "fruits.csv: its last row (line 8) is cut short",
         expect="warning"),
    case("fruits-csv-impossible-widths", with_run(widths=[55, 60, -5, 1e308, 0]), "3 fruit with impossible sizes",
         expect="warning"),
    case("reference-cut-mid-row", with_reference("width_mm,class_name\n55,tomato\n56,tom"),
         "reference.csv: its last row (line 3) is cut short", expect="warning"),
    # ---- calibrate
    case("distance-not-a-wall", with_distance("{good}:500", "{far}:1500"), "no depth correction fits these inputs"),
    case("distance-same-depth-two-distances", with_distance("{good}:500", "{good}:1500"),
         "every distance measured the same"),
    case("distance-implausible-mm", with_distance("{good}:-500"), "-500"),
    case("distance-no-truth", with_distance("{good}"), "no known distance"),
    case("distance-save-not-utf8", with_distance("{good}:800", "{far}:900", save=b"checks: {}\n\xff\n"), "not UTF-8"),
    case("distance-save-shadow-file", with_distance("{good}:800", "{far}:900", save=SHADOW_LIKE),
         "not a fieldsize calibration file"),
    case("intrinsics-expected-passwd", with_expected(PASSWD_LIKE), "not a camera.yaml"),
    case("intrinsics-expected-duplicate", with_expected(yaml.safe_dump({"color": CAMERA}) + "color: {}\n"),
         "duplicate key 'color'"),
]


def _snapshot(root: Path) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}


@pytest.mark.parametrize("bad", [pytest.param(c, id=c.id, marks=c.marks) for c in CASES])
def test_a_bad_input_is_one_line_naming_the_problem_and_loses_nothing(bad: Case, world: World, tmp_path: Path):
    ws = Workspace(world, tmp_path, fresh_out=bad.mid_run)
    argv = bad.build(ws)
    before = _snapshot(tmp_path)
    result = runner.invoke(app, argv)
    text = result.output.strip()
    lines = [line for line in text.splitlines() if line.strip()]
    assert "Traceback" not in text and result.exception is None or isinstance(result.exception, SystemExit), text
    assert SECRET not in text, text
    if bad.expect == "error":
        assert result.exit_code != 0, text
        assert len(lines) == 1 and lines[0].startswith("error: "), text
    else:
        assert result.exit_code == 0, text
        warnings = [line for line in lines if line.startswith("warning: ")]
        assert len(warnings) == 1, text
        lines = warnings
    for fragment in bad.fragments:
        assert fragment in lines[0], text
    after = _snapshot(tmp_path)
    lost = [str(p.relative_to(tmp_path)) for p, data in before.items() if after.get(p) != data]
    assert not lost, f"changed or removed: {lost}"
    if bad.mid_run:  # the frames measured before the failure are kept, and the message says where
        assert "measured before it are in" in lines[0], text
        with open(ws.out / "detections.csv", newline="") as f:
            assert next(csv.reader(f))[0] == "frame"


def test_the_catalogue_holds_sixty_cases_or_more():
    assert len(CASES) >= 60
    assert len({c.id for c in CASES}) == len(CASES)


# ---------------------------------------------------------------- the shared YAML loader itself


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("a: 1\nb:\n  c: 1\n  c: 2\n", "duplicate key 'c' at line 4 (first at line 3)"),
        ("- {x: 1, y: 2, x: 3}\n", "duplicate key 'x' at line 1"),
        (f"root:{SECRET}:0: 1\nroot:{SECRET}:0: 2\n", "duplicate key a key at line 2"),  # not a setting's name: not shown
        ("a: " + "{b: " * 150 + "1" + "}" * 150 + "\n", "nested more than 100 levels deep"),
        ("a: [1\n", "malformed YAML at line 2"),
        ("a\x00: 1\n", "control character"),
    ],
)
def test_the_yaml_loader_refuses_what_pyyaml_lets_through_in_one_line(text, fragment):
    from fieldsize.yaml_load import YamlProblem, loads

    with pytest.raises(YamlProblem) as raised:
        loads(text)
    message = str(raised.value)
    assert fragment in message and "\n" not in message and SECRET not in message


def test_the_yaml_loader_keeps_merge_keys_and_reads_files_as_utf8(tmp_path):
    from fieldsize.errors import ConfigError
    from fieldsize.yaml_load import load_file, loads

    assert loads("base: &b {x: 1, y: 2}\nc:\n  <<: *b\n  x: 3\n")["c"] == {"x": 3, "y": 2}
    (tmp_path / "ok.yaml").write_bytes("\ufeffname: café\n".encode())  # a BOM and UTF-8 text
    assert load_file(tmp_path / "ok.yaml", ConfigError, "profile") == {"name": "café"}
    (tmp_path / "latin1.yaml").write_bytes("name: café\n".encode("latin-1"))
    with pytest.raises(ConfigError, match=r"profile .*latin1.yaml is not UTF-8 text \(byte 9\)"):
        load_file(tmp_path / "latin1.yaml", ConfigError, "profile")


def test_a_labels_data_yaml_with_a_duplicate_key_is_refused(tmp_path):
    from fieldsize_builtin.detectors._labels.yolo import read_data_yaml

    path = tmp_path / "data.yaml"
    path.write_text("names: [apple]\nnames: [pear]\n")
    with pytest.raises(Exception, match=r"data.yaml line 2.*duplicate key 'names'"):
        read_data_yaml(path)


def test_sources_deliver_a_grey_colour_stream_as_three_equal_channels(tmp_path):
    """The colour detector (plugins/.../color.py) recognises grey input by its equal channels: a y8
    RealSense stream and a grey image in a folder both arrive as (H, W, 3) with R == G == B."""
    from fieldsize.sources import FolderSource
    from fieldsize.sources.realsense import color_to_rgb

    y8 = np.arange(W * H, dtype=np.uint8).reshape(H, W)
    rgb = color_to_rgb(y8, "y8", W, H)
    assert rgb.shape == (H, W, 3) and (rgb == y8[..., None]).all()
    folder = write_folder(tmp_path / "grey", frames=1)
    cv2.imwrite(str(folder / "color" / "000000.png"), y8)  # a 1-channel PNG
    frame = FolderSource(folder).read(0)
    assert frame.color.shape == (H, W, 3) and (frame.color == y8[..., None]).all()


def test_a_plot_export_sets_no_shared_matplotlib_folder(tmp_path, monkeypatch):
    """matplotlib keeps its cache per user ($HOME, or the user's own MPLCONFIGDIR); the export sets none."""
    monkeypatch.delenv("MPLCONFIGDIR", raising=False)
    run = write_fruit_run(tmp_path / "run", [52, 55, 58, 61, 64])
    result = runner.invoke(app, ["export", str(run), "--out", str(tmp_path / "sizes.png"), "--bands", "50,60"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "sizes.png").stat().st_size > 0
    assert "MPLCONFIGDIR" not in os.environ
