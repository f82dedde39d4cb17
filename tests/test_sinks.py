"""The output sinks: detections.csv, recording.rrd (read back through Rerun's reader), manifest.json."""

from __future__ import annotations

import csv
import hashlib
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from fieldsize.errors import SinkError, SourceError
from fieldsize.sinks import CsvSink, ManifestWriter, RerunSink, read_detections_csv, read_frame, read_rrd_summary
from fieldsize.sinks.csv_sink import COLUMNS
from fieldsize.survey_end import SurveyEnd
from fieldsize.types import (
    CameraIntrinsics,
    DepthSamples,
    Detections,
    Extrinsics,
    Flag,
    Frame,
    FrameResult,
    Measurements,
)

K = CameraIntrinsics(640, 480, 615.25, 616.5, 321.75, 238.25)
DETECTIONS_PER_FRAME = [2, 0, 3, 1, 2]
NAN_FRAME = 3  # its one detection has no depth and no size


def smooth_color(index: int, shape: tuple[int, int] = (480, 640)) -> np.ndarray:
    """A gradient that JPEG keeps to within a few grey levels."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    return np.dstack([xx * 255 // w, yy * 255 // h, np.full_like(xx, 40 * index % 256)]).astype(np.uint8)


def ramp_depth(index: int, shape: tuple[int, int] = (480, 640)) -> np.ndarray:
    h, w = shape
    depth = (400 + np.arange(h * w, dtype=np.int64) % 3000 + index).astype(np.uint16).reshape(h, w)
    depth[:10, :10] = 0  # holes stay holes
    return depth


def make_result(index: int, n: int, nan_sizes: bool = False, k: CameraIntrinsics = K) -> FrameResult:
    frame = Frame(
        index,
        0.5 + index / 30,
        smooth_color(index, (k.height, k.width)),
        ramp_depth(index, (k.height, k.width)),
        0.001,
        k,
        k,
        Extrinsics(np.eye(3), np.array([0.015, 0.0, 0.0])),
    )
    j = np.arange(n)
    x1 = 100.04 + (60 * j) % (k.width - 200)
    y1 = np.full(n, 120.06 % (k.height - 70))
    xyxy = np.stack([x1, y1, x1 + 49.96, y1 + 61.19], axis=1).reshape(-1, 4)
    detections = Detections(
        xyxy,
        np.full(n, 0.91234),
        np.arange(n) % 2,
        np.array(["tomato", "pepper"] * n, dtype=object)[:n],
        flags=np.where(j == 0, int(Flag.EDGE_CUT), 0),
    )
    depth = np.full(n, np.nan) if nan_sizes else 500.456 + j
    samples = DepthSamples(
        depth,
        np.full(n, 0.0 if nan_sizes else 0.8765),
        detections.center,
        flags=np.full(n, int(Flag.NO_DEPTH) if nan_sizes else 0),
    )
    centers = np.stack([-10.123 + j, 20.456 + j, depth], axis=1).reshape(-1, 3)
    measurements = Measurements(
        np.full((n, 3), np.nan) if nan_sizes else centers,
        np.full(n, np.nan) if nan_sizes else 54.321 + j,
        np.full(n, np.nan) if nan_sizes else 61.236 + j,
    )
    return FrameResult(frame, detections, samples, measurements)


def survey_results() -> list[FrameResult]:
    return [make_result(i, n, nan_sizes=i == NAN_FRAME) for i, n in enumerate(DETECTIONS_PER_FRAME)]


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rrd") / "recording.rrd"
    with RerunSink(path, jpeg_quality=90, color_every=1, depth_every=1) as sink:  # every frame's images
        for result in survey_results():
            sink.write(result)
    return path


# --- detections.csv ---------------------------------------------------------------------------


def test_csv_columns_rounding_nan_and_flags(tmp_path: Path) -> None:
    path = tmp_path / "detections.csv"
    with CsvSink(path) as sink:
        for result in survey_results():
            sink.write(result)
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == list(COLUMNS)
    assert len(rows) - 1 == sum(DETECTIONS_PER_FRAME) == sink.rows_written
    first = dict(zip(rows[0], rows[1]))
    assert first == {
        "frame": "0",
        "timestamp_s": "0.500000",
        "class_name": "tomato",
        "confidence": "0.912",
        "x1": "100.0",
        "y1": "120.1",
        "x2": "150.0",
        "y2": "181.2",
        "x_mm": "-10.12",
        "y_mm": "20.46",
        "z_mm": "500.46",
        "height_mm": "54.32",
        "width_mm": "61.24",
        "mass_g": "",  # no mass model in these results
        "depth_mm": "500.46",
        "depth_valid_fraction": "0.876",
        "flags": "edge_cut",
        "track_id": "",  # no tracker
        "outline_visible": "",  # the sampler measured no outline
    }
    assert [r[0] for r in rows[1:]] == ["0", "0", "2", "2", "2", "3", "4", "4"]  # frame 1 had no detections
    second = dict(zip(rows[0], rows[2]))
    assert (second["class_name"], second["flags"], second["height_mm"]) == ("pepper", "", "55.32")
    nan_row = dict(zip(rows[0], rows[6]))
    assert nan_row["frame"] == "3"
    for name in ("x_mm", "y_mm", "z_mm", "height_mm", "width_mm", "depth_mm"):
        assert nan_row[name] == "", name
    assert nan_row["depth_valid_fraction"] == "0.000"
    assert nan_row["flags"] == "no_depth|edge_cut"  # detection and sampler flags combined


def test_read_detections_csv_types(tmp_path: Path) -> None:
    path = tmp_path / "detections.csv"
    with CsvSink(path) as sink:
        sink.write(make_result(7, 2))
        sink.write(make_result(8, 1, nan_sizes=True))
    rows = read_detections_csv(path)
    assert [r["frame"] for r in rows] == [7, 7, 8]
    assert rows[0]["height_mm"] == pytest.approx(54.32)
    assert rows[0]["x1"] == pytest.approx(100.0)
    assert np.isnan(rows[2]["height_mm"]) and np.isnan(rows[2]["z_mm"])
    assert rows[2]["flags"] == "no_depth|edge_cut"
    assert rows[1]["class_name"] == "pepper"


def test_csv_rows_are_on_disk_before_close(tmp_path: Path) -> None:
    path = tmp_path / "detections.csv"
    sink = CsvSink(path)
    assert path.read_text() == ",".join(COLUMNS) + "\n"  # header written on open
    sink.write(make_result(0, 2))
    sink.write(make_result(1, 3))
    assert [r["frame"] for r in read_detections_csv(path)] == [0, 0, 1, 1, 1]
    sink.close()


def test_csv_closes_when_the_run_fails(tmp_path: Path) -> None:
    path = tmp_path / "detections.csv"
    with pytest.raises(ZeroDivisionError):
        with CsvSink(path) as sink:
            sink.write(make_result(0, 1))
            1 / 0
    with pytest.raises(SinkError, match="closed"):
        sink.write(make_result(1, 1))
    assert len(read_detections_csv(path)) == 1


# --- recording.rrd -----------------------------------------------------------------------------


def test_rrd_frames_boxes_camera_and_sizes(recording: Path) -> None:
    s = read_rrd_summary(recording)
    assert s["application_id"] == "fieldsize"
    assert s["finalized"] is True
    assert s["frames"] == 5
    assert s["frame_indices"] == [0, 1, 2, 3, 4]
    assert s["detections_per_frame"] == DETECTIONS_PER_FRAME
    assert s["detections"] == 8
    assert s["camera"] == {"width": 640, "height": 480, "fx": 615.25, "fy": 616.5, "cx": 321.75, "cy": 238.25}
    assert s["calibration"]["color_intrinsics"] == K.to_dict()
    assert s["calibration"]["depth_scale_m"] == 0.001
    assert s["calibration"]["depth_to_color"]["translation"] == [0.015, 0.0, 0.0]
    # per-frame means of the detections that have a size; the frame without sizes logs none
    assert sorted(s["mean_height_mm"]) == [0, 2, 4]
    assert s["mean_height_mm"][0] == pytest.approx(54.821)  # mean of 54.321 and 55.321
    assert s["mean_width_mm"][2] == pytest.approx(62.236)
    heights = s["per_detection"]["height_mm"]
    assert len(heights) == 8
    assert heights[:3] == pytest.approx([54.321, 55.321, 54.321])
    assert np.isnan(heights[5])  # the NaN frame's detection
    assert s["per_detection"]["flags"][5] == "no_depth|edge_cut"


def test_rrd_frame_images_round_trip(recording: Path) -> None:
    original = make_result(2, 3)
    got = read_frame(recording, 2)
    assert got.depth is not None and got.depth.dtype == np.uint16
    np.testing.assert_array_equal(got.depth, original.frame.depth)  # lossless, raw units
    assert got.depth_meter == pytest.approx(1000.0)
    assert got.color is not None and got.color.shape == (480, 640, 3)
    error = np.abs(got.color.astype(np.int16) - original.frame.color.astype(np.int16))
    assert error.mean() < 2.0 and np.percentile(error, 99) < 8
    np.testing.assert_allclose(got.boxes_xyxy, original.detections.xyxy, atol=1e-3)
    assert got.labels == ["tomato 54x61 mm", "pepper 55x62 mm", "tomato 56x63 mm"]


def test_rrd_empty_frame_clears_boxes_and_nan_sizes_are_labelled(recording: Path) -> None:
    empty = read_frame(recording, 1)
    assert empty.boxes_xyxy.shape == (0, 4)
    assert empty.color is not None  # the image is still logged
    assert read_frame(recording, NAN_FRAME).labels == ["tomato (no size)"]


def test_rrd_is_readable_while_still_open(tmp_path: Path) -> None:
    path = tmp_path / "recording.rrd"
    sink = RerunSink(path, flush_every=1)
    for result in survey_results()[:3]:
        sink.write(result)
    s = read_rrd_summary(path)  # every write flushes: no close needed
    assert (s["frames"], s["detections_per_frame"], s["finalized"]) == (3, [2, 0, 3], False)
    sink.close()
    assert read_rrd_summary(path)["finalized"] is True


def test_rrd_without_depth(tmp_path: Path) -> None:
    path = tmp_path / "recording.rrd"
    with RerunSink(path, log_depth=False) as sink:
        sink.write(make_result(0, 1))
    got = read_frame(path, 0)
    assert got.depth is None and got.color is not None


def test_rrd_without_fifo_support_rerun_writes_the_file_itself(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delattr(os, "mkfifo")  # as on Windows
    path = tmp_path / "recording.rrd"
    with RerunSink(path) as sink:
        for result in survey_results()[:2]:
            sink.write(result)
    s = read_rrd_summary(path)
    assert (s["frames"], s["detections_per_frame"], s["finalized"]) == (2, [2, 0], True)


def test_rrd_reader_errors_and_empty_recording(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="recording not found"):
        read_rrd_summary(tmp_path / "missing.rrd")
    (tmp_path / "garbage.rrd").write_bytes(b"not a recording")
    with pytest.raises(SourceError, match="cannot read recording"):
        read_rrd_summary(tmp_path / "garbage.rrd")
    with RerunSink(tmp_path / "empty.rrd"):
        pass
    s = read_rrd_summary(tmp_path / "empty.rrd")
    assert (s["frames"], s["detections"], s["camera"], s["finalized"]) == (0, 0, None, True)
    with pytest.raises(SourceError, match="no frame 0"):
        read_frame(tmp_path / "empty.rrd", 0)


def test_rrd_survives_a_killed_process(tmp_path: Path) -> None:
    """No __exit__, no close, no atexit: the process dies after its fifth frame."""
    path = tmp_path / "recording.rrd"
    script = f"""
        import os, signal, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_sinks import make_result
        from fieldsize.sinks import RerunSink
        sink = RerunSink({str(path)!r}, flush_every=1, color_every=1, depth_every=1)
        for i in range(5):
            sink.write(make_result(i, i % 3))
        os.kill(os.getpid(), signal.SIGKILL)
    """
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp)}
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True, timeout=120, env=env)
    assert proc.returncode == -9, proc.stderr.decode()[-2000:]
    assert list(tmp.iterdir()) == []  # the FIFO the recording is relayed through is already gone
    s = read_rrd_summary(path)
    assert (s["frames"], s["detections_per_frame"], s["finalized"]) == (5, [0, 1, 2, 0, 1], False)
    np.testing.assert_array_equal(read_frame(path, 4).depth, make_result(4, 1).frame.depth)


@pytest.mark.slow
def test_ctrl_c_mid_run_leaves_valid_files(tmp_path: Path) -> None:
    """SIGINT lands wherever the loop happens to be; the with-blocks still close both files."""
    script = f"""
        import faulthandler, json, os, signal, sys, threading
        faulthandler.dump_traceback_later(100)  # where it hangs, should it ever hang
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_sinks import make_result
        from fieldsize.sinks import CsvSink, RerunSink
        # A shell that starts a job in the background (`cmd &`) makes it ignore SIGINT, and Python then
        # raises no KeyboardInterrupt: take Ctrl-C as a terminal would deliver it, whoever started us.
        signal.signal(signal.SIGINT, signal.default_int_handler)
        threading.Timer(1.5, os.kill, (os.getpid(), signal.SIGINT)).start()
        try:
            with CsvSink({str(tmp_path / "d.csv")!r}) as csv_sink, RerunSink({str(tmp_path / "r.rrd")!r}) as rrd:
                for i in range(100_000):
                    r = make_result(i, 1 + i % 3)
                    csv_sink.write(r)
                    rrd.write(r)
        except KeyboardInterrupt:
            print(json.dumps([csv_sink.rows_written, rrd.frames_written]))
    """
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True, timeout=120)
    assert proc.returncode == 0, proc.stderr.decode()[-4000:]
    rows_written, frames_written = json.loads(proc.stdout.decode().strip().splitlines()[-1])
    assert frames_written > 4
    rows = read_detections_csv(tmp_path / "d.csv")
    # Every frame in the CSV is whole; the signal may land after a frame's rows are on disk but before
    # the sink counted them, so the file may hold one frame more than the count.
    per_frame: dict[int, int] = {}
    for r in rows:
        per_frame[r["frame"]] = per_frame.get(r["frame"], 0) + 1
    assert sorted(per_frame) == list(range(len(per_frame)))
    assert all(count == 1 + f % 3 for f, count in per_frame.items())
    last = len(per_frame) - 1
    assert len(rows) in (rows_written, rows_written + 1 + last % 3)
    s = read_rrd_summary(tmp_path / "r.rrd")
    assert s["finalized"] is True
    # the frame being logged when the signal came may be in the file in part (its image, not its boxes)
    assert s["frames"] in (frames_written, frames_written + 1)
    assert s["detections_per_frame"][:frames_written] == [1 + i % 3 for i in range(frames_written)]


@pytest.mark.slow
def test_full_disk_raises_and_leaves_valid_files(tmp_path: Path) -> None:
    """A file-size limit makes writes fail mid-run like a full disk; each sink raises SinkError and
    cuts its file back to the last complete frame."""
    small = CameraIntrinsics(160, 120, 150.0, 150.0, 80.0, 60.0)
    script = f"""
        import json, resource, signal, sys
        import numpy as np
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_sinks import make_result
        from fieldsize.errors import SinkError, SourceError
        from fieldsize.sinks import CsvSink, RerunSink
        from fieldsize.types import CameraIntrinsics
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (150_000, 150_000))
        k = CameraIntrinsics(160, 120, 150.0, 150.0, 80.0, 60.0)
        written = {{}}
        for name, sink in (("csv", CsvSink({str(tmp_path / "d.csv")!r})),
                           ("rrd", RerunSink({str(tmp_path / "r.rrd")!r}, flush_timeout_s=2.0, flush_every=1))):
            written[name] = None
            for i in range(200):
                r = make_result(i, 150, k=k)
                r.frame.depth[:] = np.random.default_rng(i).integers(0, 5000, r.frame.depth.shape)
                try:
                    sink.write(r)
                except SinkError as exc:
                    written[name] = (i, str(exc))
                    break
        print(json.dumps(written))
    """
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True, timeout=120)
    assert proc.returncode == 0, proc.stderr.decode()[-2000:]
    written = json.loads(proc.stdout.decode().strip().splitlines()[-1])
    for name in ("csv", "rrd"):
        assert written[name] is not None, f"{name}: no SinkError under a file-size limit"
        failed_at, message = written[name]
        assert failed_at > 0 and "File too large" in message and "\n" not in message
    rows = read_detections_csv(tmp_path / "d.csv")
    assert len(rows) == 150 * written["csv"][0]
    assert rows[-1]["frame"] == written["csv"][0] - 1
    s = read_rrd_summary(tmp_path / "r.rrd")
    assert s["frames"] == written["rrd"][0], s
    assert s["camera"]["width"] == small.width


# --- manifest.json ---------------------------------------------------------------------------


def new_manifest(path: Path, input_path: Path | str | None, **kwargs: object) -> ManifestWriter:
    return ManifestWriter(
        path,
        profile={"name": "tomato-d435", "sampler": {"name": "bbox-median", "options": {"k": 0.5}}},
        plugins={"sampler": {"name": "bbox-median", "version": "0.1.0", "options": {"k": 0.5}}},
        input_path=input_path,
        source_info={"kind": "realsense-file", "fps": np.int64(30), "depth_scale": np.float64(0.001)},
        profile_path="profiles/tomato-d435.yaml",
        **kwargs,  # type: ignore[arg-type]
    )


def test_manifest_fields_and_periodic_rewrite(tmp_path: Path) -> None:
    data = tmp_path / "input.db3"
    data.write_bytes(os.urandom(3 * 1024 * 1024 + 17))  # more than one hash chunk
    path = tmp_path / "manifest.json"
    writer = new_manifest(path, data, rewrite_every=2)
    m = json.loads(path.read_text())
    assert m["status"] == "running" and m["end_time"] is None
    assert m["input"] == {
        "path": str(data),
        "kind": "file",
        "size_bytes": 3 * 1024 * 1024 + 17,
        "sha256": hashlib.sha256(data.read_bytes()).hexdigest(),
    }
    assert m["source"] == {"kind": "realsense-file", "fps": 30, "depth_scale": 0.001}
    assert m["plugins"]["sampler"] == {"name": "bbox-median", "version": "0.1.0", "options": {"k": 0.5}}
    assert m["profile"]["name"] == "tomato-d435"
    assert set(m["software"]) == {"fieldsize", "python", "numpy", "opencv", "pyrealsense2", "rerun", "onnxruntime", "platform"}
    assert m["software"]["numpy"] == np.__version__
    assert m["software"]["rerun"].startswith("0.41")
    assert m["start_time"].endswith("+00:00")

    writer.write(make_result(0, 2))
    assert json.loads(path.read_text())["frames"] == 0  # not yet rewritten
    writer.write(make_result(1, 3))
    m = json.loads(path.read_text())
    assert (m["frames"], m["detections"], m["status"]) == (2, 5, "running")

    writer.write(make_result(2, 1))
    writer.finish(SurveyEnd("complete", {"frames": 3, "height_mm": {"mean": float("nan")}}))
    m = json.loads(path.read_text())
    assert (m["frames"], m["detections"], m["status"]) == (3, 6, "complete")
    assert m["end_time"] >= m["start_time"]
    assert m["stats"] == {"frames": 3, "height_mm": {"mean": None}}  # NaN is not JSON
    assert not list(tmp_path.glob(".*.tmp"))


def test_manifest_hashes_a_folder_by_names_and_contents(tmp_path: Path) -> None:
    folder = tmp_path / "kinect"
    (folder / "depth").mkdir(parents=True)
    (folder / "color_0.jpg").write_bytes(b"abc")
    (folder / "depth" / "0.png").write_bytes(b"defg")

    def folder_input() -> dict[str, object]:
        new_manifest(tmp_path / "manifest.json", folder)
        return json.loads((tmp_path / "manifest.json").read_text())["input"]

    first = folder_input()
    assert (first["kind"], first["files"], first["size_bytes"]) == ("folder", 2, 7)
    assert folder_input()["sha256"] == first["sha256"]
    (folder / "depth" / "0.png").rename(folder / "depth" / "1.png")
    renamed = folder_input()["sha256"]
    assert renamed != first["sha256"]
    (folder / "depth" / "1.png").write_bytes(b"defh")
    assert folder_input()["sha256"] not in (first["sha256"], renamed)


def test_manifest_records_how_the_run_ended(tmp_path: Path) -> None:
    path = tmp_path / "manifest.json"
    with pytest.raises(KeyboardInterrupt):
        with new_manifest(path, "camera") as writer:
            writer.write(make_result(0, 1))
            raise KeyboardInterrupt
    m = json.loads(path.read_text())
    assert (m["status"], m["frames"], m["input"]) == ("interrupted", 1, {"path": "camera", "kind": "other"})
    assert m["end_time"] is not None

    with pytest.raises(SinkError):
        with new_manifest(path, None):
            raise SinkError("cannot write out/detections.csv: No space left on device")
    assert json.loads(path.read_text())["status"] == "failed: cannot write out/detections.csv: No space left on device"

    with pytest.raises(ValueError):
        with new_manifest(path, None) as writer:
            writer.end("failed: bad frame\n at 3")  # an explicit end is kept
            raise ValueError("later")
    assert json.loads(path.read_text())["status"] == "failed: bad frame at 3"

    with new_manifest(path, None):
        pass
    assert json.loads(path.read_text())["status"] == "complete"


def test_manifest_rewrite_is_atomic(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "manifest.json"
    writer = new_manifest(path, None, rewrite_every=1)
    writer.write(make_result(0, 2))
    before = path.read_text()

    def failing_replace(src: object, dst: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(SinkError, match="No space left on device"):
        writer.write(make_result(1, 2))
    assert path.read_text() == before  # the old manifest is untouched and still valid JSON
    assert json.loads(before)["frames"] == 1
    assert not list(tmp_path.glob(".*.tmp"))


# --- unwritable outputs --------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["detections.csv", "recording.rrd", "manifest.json"])
def test_unwritable_directory_raises_sink_error(tmp_path: Path, name: str) -> None:
    blocker = tmp_path / "out"
    blocker.write_text("a file where the output folder should be")  # fails for root too, unlike chmod
    path = blocker / name
    with pytest.raises(SinkError) as info:
        if name.endswith(".csv"):
            CsvSink(path)
        elif name.endswith(".rrd"):
            RerunSink(path)
        else:
            new_manifest(path, None)
    message = str(info.value)
    assert str(path) in message and "\n" not in message
