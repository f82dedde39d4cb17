"""Inputs: RealSense recordings written for real with the SDK, folders of frames, and the no-camera errors."""

from __future__ import annotations

import json
import os
import sqlite3
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from fieldsize.errors import NoCameraError, SourceError
from fieldsize.geometry import deproject, project, register_depth
from fieldsize.sources import FolderSource, LiveSource, RecordingSource, open_source, record_live
from fieldsize.sources.realsense import color_to_rgb
from fieldsize.sources.rs_writer import RealSenseWriter
from fieldsize.types import CameraIntrinsics, Extrinsics

H, W = 480, 640
COLOR = CameraIntrinsics(W, H, 615.5, 614.25, 320.75, 239.5)
DEPTH = CameraIntrinsics(W, H, 385.5, 385.5, 321.25, 238.75)
BASELINE_M = 0.015


def frame_color(i: int) -> np.ndarray:
    """A colour image that names its frame: pixel (0, 0) is (i, 255 - i, 7), plus a horizontal ramp."""
    color = np.zeros((H, W, 3), np.uint8)
    color[:, :, 1] = np.arange(W, dtype=np.uint16)[None, :] * 255 // (W - 1)
    color[0, 0] = (i, 255 - i, 7)
    return color


def plane_with_box(far: int, near: int, rows: slice, cols: slice) -> np.ndarray:
    depth = np.full((H, W), far, np.uint16)
    depth[rows, cols] = near
    return depth


def write_recording(path: Path, n: int, color_intr=COLOR, depth_intr=DEPTH, ext=None, depth_scale=0.001,
                    depth=None) -> Path:
    """n frames; depth is `depth` in every frame, or by default a wall at 1000 + 10 i mm in frame i."""
    ext = ext if ext is not None else Extrinsics(np.eye(3), [BASELINE_M, 0.0, 0.0])
    with RealSenseWriter(path, color_intr, depth_intr, ext, depth_scale=depth_scale) as writer:
        for i in range(n):
            plane = np.full((depth_intr.height, depth_intr.width), 1000 + 10 * i, np.uint16)
            writer.write(frame_color(i), depth if depth is not None else plane)
    return path


def write_sdk_recording(path: Path, streams: dict[str, tuple[str, np.ndarray]], n: int = 3) -> Path:
    """A .db3 with the given streams ({'depth' or 'color': (format name, pixels)}), written by the SDK's recorder.

    Unlike RealSenseWriter (always rgb8 colour plus z16 depth), this writes any stream set and colour format.
    """
    import pyrealsense2 as rs

    dev = rs.software_device()
    sensors, profiles = {}, {}
    for uid, (kind, (fmt, pixels)) in enumerate(streams.items()):
        sensor = dev.add_sensor("Stereo Module" if kind == "depth" else "RGB Camera")
        vs = rs.video_stream()
        vs.type, vs.index, vs.uid = (rs.stream.depth if kind == "depth" else rs.stream.color), 0, uid
        vs.width, vs.height, vs.fps = W, H, 30
        vs.bpp, vs.fmt = pixels.nbytes // (W * H), getattr(rs.format, fmt)
        intr = rs.intrinsics()
        intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy = W, H, 600.0, 600.0, 320.0, 240.0
        vs.intrinsics = intr
        profiles[kind] = sensor.add_video_stream(vs).as_video_stream_profile()
        if kind == "depth":
            sensor.add_read_only_option(rs.option.depth_units, 0.001)
        sensors[kind] = sensor
    if len(profiles) == 2:
        identity = rs.extrinsics()
        identity.rotation, identity.translation = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], [0.0, 0.0, 0.0]
        profiles["depth"].register_extrinsics_to(profiles["color"], identity)
    recorder = rs.recorder(str(path), dev)
    syncer = rs.syncer()
    for kind, sensor in sensors.items():
        sensor.open(profiles[kind])
        sensor.start(syncer)
    for i in range(n):
        for kind, (fmt, pixels) in streams.items():
            f = rs.software_video_frame()
            f.pixels, f.bpp, f.stride = pixels, pixels.nbytes // (W * H), pixels.nbytes // H
            f.timestamp, f.domain, f.frame_number = i * 1000 / 30, rs.timestamp_domain.hardware_clock, i
            f.profile = profiles[kind]
            sensors[kind].on_video_frame(f)
    for sensor in sensors.values():
        sensor.stop()
        sensor.close()
    del recorder
    return path


def read_all(source) -> list:
    with source:
        return list(source.frames())


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """12 frames, the colour camera 15 mm right of the depth camera, both with their own intrinsics."""
    folder = tmp_path_factory.mktemp("rec")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(folder))
        return write_recording(folder / "twelve.db3", 12)


def camera_connected() -> bool:
    import pyrealsense2 as rs

    return len(rs.context().query_devices()) > 0


# --- RealSense recordings ---------------------------------------------------------------------------


def test_recording_yields_every_frame_in_order(recording):
    source = RecordingSource(recording)
    frames = read_all(source)
    assert len(frames) == 12
    assert [f.index for f in frames] == list(range(12))
    assert [tuple(f.color[0, 0]) for f in frames] == [(i, 255 - i, 7) for i in range(12)]
    assert [int(f.depth[240, 320]) for f in frames] == [1000 + 10 * i for i in range(12)]  # each with its own depth
    np.testing.assert_allclose([f.timestamp_s for f in frames], np.arange(12) / 30.0, atol=1e-6)
    assert frames[5].color.dtype == np.uint8 and frames[5].color.shape == (H, W, 3)
    np.testing.assert_array_equal(frames[5].color[1:, :, 1], frame_color(5)[1:, :, 1])  # RGB order kept
    assert source.info["frames_read"] == 12 and source.info["recorded_color_frames"] == 12
    assert source.info["first_timestamp_ms"] == pytest.approx(0.0)
    assert source.timings_ms["decode"] > 0 and source.timings_ms["align"] > 0


def test_recording_info_describes_device_streams_and_cameras(recording):
    with RecordingSource(recording) as source:
        info = json.loads(json.dumps(source.info))  # the manifest writes it as JSON
    assert info["kind"] == "realsense-recording" and info["path"] == str(recording)
    assert info["device"] == "fieldsize synthetic D435" and info["serial"] == "000000000000"
    streams = {s["stream"]: s for s in info["streams"]}
    assert streams["color"] == {"stream": "color", "format": "rgb8", "fps": 30, "width": W, "height": H}
    assert streams["depth"] == {"stream": "depth", "format": "z16", "fps": 30, "width": W, "height": H}
    assert info["color_intrinsics"]["fx"] == pytest.approx(615.5) and info["color_intrinsics"]["cy"] == 239.5
    assert info["depth_intrinsics"]["cx"] == pytest.approx(321.25)
    assert info["depth_to_color"]["translation"] == pytest.approx([BASELINE_M, 0.0, 0.0])
    assert info["depth_scale"] == 0.001 and info["duration_s"] >= 0 and info["depth_aligned_by"] == "rs.align"


def test_recording_intrinsics_extrinsic_and_depth_units_come_from_the_file(tmp_path):
    coeffs = (0.12, -0.25, 0.001, -0.0005, 0.09)
    color = CameraIntrinsics(W, H, 610.0, 611.0, 318.0, 242.0, coeffs)
    rotation = Rotation.from_euler("xyz", [0.4, -1.2, 0.25], degrees=True).as_matrix()
    ext = Extrinsics(rotation, [0.0147, 0.0003, -0.0002])
    path = write_recording(tmp_path / "d405.db3", 2, color_intr=color, ext=ext, depth_scale=0.0001,
                           depth=np.full((H, W), 5000, np.uint16))
    frames = read_all(RecordingSource(path))
    f = frames[0]
    assert f.depth_scale == 0.0001  # not the 0.001 a D435 uses: read from the depth sensor
    for got, want in ((f.intrinsics, color), (f.depth_intrinsics, DEPTH)):
        assert (got.width, got.height) == (want.width, want.height)
        np.testing.assert_allclose([got.fx, got.fy, got.cx, got.cy], [want.fx, want.fy, want.cx, want.cy], rtol=1e-6)
        np.testing.assert_allclose(got.coeffs, want.coeffs, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(f.depth_to_color.rotation, rotation, atol=1e-6)
    np.testing.assert_allclose(f.depth_to_color.translation, [0.0147, 0.0003, -0.0002], atol=1e-7)
    # A plane at 0.5 m (5000 units of 0.1 mm) stays 0.5 m after alignment.
    assert np.median(f.depth[f.depth > 0]) == 5000 and f.depth_mm()[240, 320] == pytest.approx(500.0)


def test_alignment_shifts_a_box_edge_by_the_baseline_disparity(tmp_path):
    # Same intrinsics for both cameras, so the only effect of alignment is the baseline: u_c = u_d + f*B/z.
    depth = plane_with_box(1000, 500, slice(200, 280), slice(300, 400))
    path = write_recording(tmp_path / "edge.db3", 1, color_intr=COLOR, depth_intr=COLOR, depth=depth)
    (frame,) = read_all(RecordingSource(path))
    shift_near = COLOR.fx * BASELINE_M / 0.5  # 18.5 px
    shift_far = COLOR.fx * BASELINE_M / 1.0  # 9.2 px
    row = frame.depth[240]
    near = np.nonzero(row == 500)[0]
    assert abs(near.min() - (300 + shift_near)) <= 1.0 and abs(near.max() - (399 + shift_near)) <= 1.0
    assert len(near) == pytest.approx(100, abs=1)
    # Between the far wall's last column and the box: the wall the depth camera could not see.
    wall_left = np.nonzero(row[: near.min()] == 1000)[0].max()
    assert abs(wall_left - (299 + shift_far)) <= 1.0
    assert (row[wall_left + 1 : near.min()] == 0).all()
    assert abs(np.nonzero(row)[0].min() - shift_far) <= 1.0  # the wall moved right: the left border is empty
    rows_near = np.nonzero(frame.depth[:, 350] == 500)[0]
    assert (rows_near.min(), rows_near.max()) == (200, 279)  # a horizontal baseline moves nothing vertically


def test_alignment_maps_a_plane_and_box_through_both_camera_models(tmp_path):
    depth = plane_with_box(1200, 600, slice(150, 330), slice(250, 390))
    path = write_recording(tmp_path / "models.db3", 1, depth=depth)
    (frame,) = read_all(RecordingSource(path))
    ext = Extrinsics(np.eye(3), [BASELINE_M, 0.0, 0.0])

    def to_color(u_d: float, v_d: float, z_mm: float) -> np.ndarray:
        return project(COLOR, ext.apply(deproject(DEPTH, [[u_d, v_d]], [z_mm]) / 1000.0) * 1000.0)[0]

    left_top = to_color(249.5, 149.5, 600.0)
    right_bottom = to_color(389.5, 329.5, 600.0)
    vs, us = np.nonzero(frame.depth == 600)
    assert abs(us.min() - left_top[0]) <= 1.0 and abs(us.max() - right_bottom[0]) <= 1.0
    assert abs(vs.min() - left_top[1]) <= 1.0 and abs(vs.max() - right_bottom[1]) <= 1.0
    # The wall is the only other value and covers the colour image wherever the wider depth view reaches.
    assert set(np.unique(frame.depth)) <= {0, 600, 1200}
    assert (frame.depth[20:460, 40:600][frame.depth[20:460, 40:600] != 600] == 1200).mean() > 0.95


@pytest.mark.parametrize("suffix", [".db3", ".bag"])
def test_missing_recording(tmp_path, suffix):
    with pytest.raises(SourceError, match="recording not found"):
        RecordingSource(tmp_path / f"nothing{suffix}")


@pytest.mark.parametrize(
    ("name", "content"),
    [
        ("notes.db3", b"tomato row 7, left side\n" * 40),
        ("noise.db3", np.random.default_rng(0).integers(0, 256, 50_000, dtype=np.uint8).tobytes()),
        ("empty.db3", b""),
        ("notes.bag", b"tomato row 7\n"),
    ],
)
def test_a_file_that_is_no_recording(tmp_path, name, content):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(SourceError, match="not a RealSense recording") as err:
        read_all(RecordingSource(path))
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_an_sqlite_database_that_is_no_recording(tmp_path):
    path = tmp_path / "other.db3"
    with sqlite3.connect(path) as db:
        db.execute("CREATE TABLE fruit (id INTEGER)")
    with pytest.raises(SourceError, match="not a RealSense recording"):
        read_all(RecordingSource(path))


def test_a_recording_cut_in_half_is_reported_truncated(recording, tmp_path):
    # The SDK cannot open a cut .db3 at all (SQLite says "malformed"); say so before it tries.
    data = recording.read_bytes()
    cut = tmp_path / "cut.db3"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(SourceError, match=r"recording is truncated \(\d+ of \d+ bytes\)"):
        read_all(RecordingSource(cut))


def test_a_recording_with_a_damaged_frame_yields_the_frames_before_it_then_fails(recording, tmp_path):
    # The SDK stops silently at a frame it cannot decode; the source keeps what came before and says why.
    damaged = tmp_path / "damaged.db3"
    damaged.write_bytes(recording.read_bytes())
    with sqlite3.connect(damaged) as db:
        ids = [i for (i,) in db.execute(
            "SELECT messages.id FROM messages JOIN topics ON messages.topic_id = topics.id "
            "WHERE topics.name LIKE '%Color_0/image/data%' ORDER BY messages.id")]
        db.execute("UPDATE messages SET data = ? WHERE id = ?", (b"\x00" * 100, ids[7]))
    source = RecordingSource(damaged)
    got = []
    with pytest.raises(SourceError, match="truncated or corrupt: it ended after 7 frames but holds 12") as err:
        with source:
            for frame in source.frames():
                got.append(frame)
    assert [tuple(f.color[0, 0]) for f in got] == [(i, 255 - i, 7) for i in range(7)]
    assert str(damaged) in str(err.value)


@pytest.mark.parametrize("stream", ["depth", "color"])
def test_a_recording_without_depth_or_colour(tmp_path, stream):
    only = "color" if stream == "depth" else "depth"
    pixels = {"depth": ("z16", np.zeros((H, W), np.uint16)), "color": ("rgb8", np.zeros((H, W, 3), np.uint8))}
    path = write_sdk_recording(tmp_path / f"{only}_only.db3", {only: pixels[only]})
    with pytest.raises(SourceError, match=f"no {stream} stream") as err:
        read_all(RecordingSource(path))
    assert str(path) in str(err.value)


def test_recording_read_without_a_with_block_opens_and_closes_itself(recording):
    assert len(list(RecordingSource(recording))) == 12


def test_a_recording_written_faster_than_real_time_loses_no_frame(tmp_path):
    # Synthetic files span a few milliseconds: a real-time start (pipeline.start) plays them through before
    # it can be paused, and lost the first frames or all of them in about half the reads here.
    path = write_recording(tmp_path / "short.db3", 2)
    for _ in range(8):
        frames = read_all(RecordingSource(path))
        assert [(f.index, int(f.depth[240, 320])) for f in frames] == [(0, 1000), (1, 1010)]


def test_stopping_a_playback_midway_returns_at_once(recording):
    # A non-real-time playback waits for its frames to be taken; closing it early must not wait forever.
    def read_three_then_stop(results: list) -> None:
        frames = RecordingSource(recording).frames()
        results.extend(next(frames).index for _ in range(3))
        frames.close()
        with RecordingSource(recording) as source:
            for frame in source.frames():
                if frame.index == 5:
                    break
        results.append("closed")

    results: list = []
    worker = threading.Thread(target=read_three_then_stop, args=(results,), daemon=True)
    worker.start()
    worker.join(timeout=30)
    assert not worker.is_alive(), "closing a playback midway hung"
    assert results == [0, 1, 2, "closed"]


# --- colour formats ------------------------------------------------------------------------------------


def yuyv_grey_ramp() -> np.ndarray:
    """Y from 16 to 235 across the image, U = V = 128: a grey ramp from black to white."""
    yuyv = np.full((H, W, 2), 128, np.uint8)
    yuyv[..., 0] = np.linspace(16, 235, W).astype(np.uint8)[None, :]
    return yuyv


@pytest.mark.parametrize("fmt", ["bgr8", "yuyv"])
def test_colour_recorded_as_bgr8_or_yuyv_plays_back_as_rgb(tmp_path, fmt):
    rgb = frame_color(3)
    pixels = rgb[..., ::-1].copy() if fmt == "bgr8" else yuyv_grey_ramp()
    streams = {"depth": ("z16", np.full((H, W), 700, np.uint16)), "color": (fmt, pixels)}
    source = RecordingSource(write_sdk_recording(tmp_path / f"{fmt}.db3", streams))
    frames = read_all(source)
    assert len(frames) == 3 and {s["format"] for s in source.info["streams"]} == {"z16", fmt}
    color = frames[2].color
    assert color.shape == (H, W, 3) and color.dtype == np.uint8
    if fmt == "bgr8":
        np.testing.assert_array_equal(color, rgb)
    else:
        assert (color[..., 0] == color[..., 1]).all() and (color[..., 1] == color[..., 2]).all()
        assert color[0, 0, 0] == 0 and color[0, -1, 0] >= 254 and (np.diff(color[0, :, 0].astype(int)) >= 0).all()
    # One camera model and an identity extrinsic: depth is already aligned and is passed on untouched
    # (rs.align would leave about 7 % of rows and columns empty at this one-to-one scale).
    assert (frames[2].depth == 700).all() and source.info["depth_aligned_by"] == "none (already aligned)"


def test_a_recording_with_an_unsupported_colour_format_fails_when_opened(tmp_path):
    streams = {"depth": ("z16", np.zeros((H, W), np.uint16)), "color": ("raw16", np.zeros((H, W), np.uint16))}
    path = write_sdk_recording(tmp_path / "raw.db3", streams)
    with pytest.raises(SourceError, match="colour stream format 'raw16' is not supported"):
        RecordingSource(path).open()


def test_color_formats_become_rgb():
    rng = np.random.default_rng(4)
    rgb = rng.integers(0, 256, (4, 6, 3), dtype=np.uint8)
    np.testing.assert_array_equal(color_to_rgb(rgb, "rgb8", 6, 4), rgb)
    assert not np.shares_memory(color_to_rgb(rgb, "rgb8", 6, 4), rgb)  # the SDK reuses its buffers
    np.testing.assert_array_equal(color_to_rgb(rgb[..., ::-1].copy(), "bgr8", 6, 4), rgb)
    alpha = np.full((4, 6, 1), 255, np.uint8)
    np.testing.assert_array_equal(color_to_rgb(np.concatenate([rgb, alpha], 2), "rgba8", 6, 4), rgb)
    np.testing.assert_array_equal(color_to_rgb(np.concatenate([rgb[..., ::-1], alpha], 2), "bgra8", 6, 4), rgb)
    gray = rng.integers(0, 256, (4, 6), dtype=np.uint8)
    np.testing.assert_array_equal(color_to_rgb(gray, "y8", 6, 4), np.stack([gray] * 3, axis=2))


def test_yuyv_and_uyvy_become_rgb():
    # Y ramps across the row; U = V = 128 is grey, V = 240 is strongly red.
    y = np.array([[16, 60, 120, 235]], np.uint8)
    yuyv_grey = np.stack([y, np.full_like(y, 128)], axis=2)  # Y0 U Y1 V, with U = V = 128
    grey = color_to_rgb(yuyv_grey, "yuyv", 4, 1)
    assert (grey[..., 0] == grey[..., 1]).all() and (grey[..., 1] == grey[..., 2]).all()
    assert grey[0, 0, 0] == 0 and grey[0, 3, 0] == 255 and np.all(np.diff(grey[0, :, 0].astype(int)) > 0)
    red = color_to_rgb(np.array([[[120, 128], [120, 240]]], np.uint8), "yuyv", 2, 1)
    assert red[0, 0, 0] > 200 and red[0, 0, 1] < 100
    uyvy = np.array([[[128, 120], [240, 120]]], np.uint8)  # U Y0 V Y1
    np.testing.assert_array_equal(color_to_rgb(uyvy, "uyvy", 2, 1), red)


def test_mjpeg_becomes_rgb_and_unknown_formats_fail():
    rgb = np.zeros((32, 48, 3), np.uint8)
    rgb[:, :24] = (220, 30, 30)
    rgb[:, 24:] = (30, 30, 220)
    ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    decoded = color_to_rgb(jpeg, "mjpeg", 48, 32)
    assert np.abs(decoded[4:28, 4:20].astype(int) - rgb[4:28, 4:20]).max() < 12  # red stays red
    assert np.abs(decoded[4:28, 28:44].astype(int) - rgb[4:28, 28:44]).max() < 12
    with pytest.raises(SourceError, match="colour stream format 'raw16' is not supported"):
        color_to_rgb(np.zeros((4, 6), np.uint16), "raw16", 6, 4)
    with pytest.raises(SourceError, match="a bgr8 colour frame holds 48 bytes, not the 6x4x3 expected"):
        color_to_rgb(np.zeros((4, 6, 2), np.uint8), "bgr8", 6, 4)


# --- live camera ---------------------------------------------------------------------------------------


def test_live_source_without_a_camera_says_so_in_one_line():
    if camera_connected():
        pytest.skip("a RealSense camera is connected")
    with pytest.raises(NoCameraError, match=r"^no RealSense camera connected") as err:
        read_all(LiveSource())
    assert "\n" not in str(err.value)


def test_record_live_without_a_camera_says_so_and_writes_nothing(tmp_path):
    if camera_connected():
        pytest.skip("a RealSense camera is connected")
    out = tmp_path / "row1.db3"
    with pytest.raises(NoCameraError, match=r"^no RealSense camera connected"):
        record_live(out, seconds=1.0, frames=None)
    assert not out.exists()


def test_record_live_writes_only_db3(tmp_path):
    with pytest.raises(SourceError, match=r"recordings are written as \.db3.*not '\.bag'") as err:
        record_live(tmp_path / "row1.bag", seconds=1.0, frames=None)
    assert not isinstance(err.value, NoCameraError)


@pytest.mark.hardware
def test_live_camera_frames_are_aligned_rgb_and_depth():
    if not camera_connected():
        pytest.skip("no RealSense camera connected")
    source = LiveSource(frames=5)
    frames = read_all(source)
    assert [f.index for f in frames] == list(range(5))
    assert frames[-1].color.shape == (480, 640, 3) and frames[-1].depth.shape == (480, 640)
    assert 0 < frames[-1].depth_scale < 0.01 and source.info["serial"]


@pytest.mark.hardware
def test_record_live_then_play_back_every_frame(tmp_path):
    if not camera_connected():
        pytest.skip("no RealSense camera connected")
    out = tmp_path / "live.db3"
    written = record_live(out, seconds=None, frames=30)
    frames = read_all(RecordingSource(out))
    assert written == 30 and abs(len(frames) - written) <= 2  # the recorder starts with the first frameset


# --- depth registration and folders ----------------------------------------------------------------------

KINECT_DEPTH = CameraIntrinsics(512, 424, 365.5, 365.5, 257.25, 206.75)
KINECT_COLOR = CameraIntrinsics(960, 540, 532.0, 531.5, 478.5, 271.25)
KINECT_EXT = Extrinsics(Rotation.from_euler("xyz", [0.6, -0.9, 0.3], degrees=True).as_matrix(), [0.052, 0.0015, -0.002])
PLANE_MM, BOX_MM = 1500.0, 800.0
BOX_ROWS, BOX_COLS = (140, 230), (180, 300)  # depth pixels of the box's front face, end exclusive


def expected_registration(depth_intr, color_intr, ext) -> np.ndarray:
    """Ray-cast the plane-and-box scene from every colour pixel: the true z there, 0 where the depth camera is blind.

    The scene lives in the depth camera's frame: a wall at z = PLANE_MM and a box face at z = BOX_MM whose
    footprint is BOX_ROWS x BOX_COLS depth pixels.
    """
    v, u = np.mgrid[0 : color_intr.height, 0 : color_intr.width]
    rays_c = np.stack([(u - color_intr.cx) / color_intr.fx, (v - color_intr.cy) / color_intr.fy, np.ones(u.shape)], -1)
    inv = ext.inverse()
    rays_d = rays_c @ inv.rotation.T  # directions in the depth frame
    origin_d = inv.translation * 1000.0  # colour centre in the depth frame, mm

    def hit(z_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = (z_mm - origin_d[2]) / rays_d[..., 2]
        p = origin_d + s[..., None] * rays_d
        ud = depth_intr.fx * p[..., 0] / p[..., 2] + depth_intr.cx
        vd = depth_intr.fy * p[..., 1] / p[..., 2] + depth_intr.cy
        return s, ud, vd

    def in_box(ud, vd):
        inside_u = (ud >= BOX_COLS[0] - 0.5) & (ud < BOX_COLS[1] - 0.5)
        return inside_u & (vd >= BOX_ROWS[0] - 0.5) & (vd < BOX_ROWS[1] - 0.5)

    def in_view(ud, vd):
        return (ud >= -0.5) & (ud < depth_intr.width - 0.5) & (vd >= -0.5) & (vd < depth_intr.height - 0.5)

    # Colour rays have unit z, so the ray parameter at a hit is the z the colour camera sees there.
    z_box, ub, vb = hit(BOX_MM)
    z_wall, uw, vw = hit(PLANE_MM)
    out = np.where(in_view(uw, vw), np.round(z_wall), 0)
    out = np.where(in_box(uw, vw), 0, out)  # wall behind the box: hidden from the depth camera
    out = np.where(in_box(ub, vb), np.round(z_box), out)
    return out.astype(np.int64)


def scene_depth(depth_intr) -> np.ndarray:
    depth = np.full((depth_intr.height, depth_intr.width), int(PLANE_MM), np.uint16)
    depth[BOX_ROWS[0] : BOX_ROWS[1], BOX_COLS[0] : BOX_COLS[1]] = int(BOX_MM)
    return depth


def boundary_band(labels: np.ndarray, px: int = 1) -> np.ndarray:
    """Pixels within `px` of a change in `labels` (where a one-pixel footprint decision may go either way)."""
    edge = np.zeros(labels.shape, bool)
    edge[:, 1:] |= labels[:, 1:] != labels[:, :-1]
    edge[:, :-1] |= labels[:, 1:] != labels[:, :-1]
    edge[1:] |= labels[1:] != labels[:-1]
    edge[:-1] |= labels[1:] != labels[:-1]
    return cv2.dilate(edge.astype(np.uint8), np.ones((2 * px + 1, 2 * px + 1), np.uint8)) > 0


def test_register_depth_puts_a_plane_and_a_box_where_projection_says():
    got = register_depth(scene_depth(KINECT_DEPTH), KINECT_DEPTH, KINECT_COLOR, KINECT_EXT, 0.001).astype(np.int64)
    want = expected_registration(KINECT_DEPTH, KINECT_COLOR, KINECT_EXT)
    labels = np.select([want == 0, want < 1000], [0, 1], 2)
    trusted = ~boundary_band(labels)
    assert np.abs(got - want)[trusted].max() <= 1  # z in the colour camera, to the millimetre
    assert (labels == 1).sum() > 20_000 and (labels == 0)[trusted].sum() > 2_000  # a box, and its shadow
    # The tilt of the colour camera makes the wall's z vary across the image: registered z follows it.
    wall = got[trusted & (labels == 2)]
    assert wall.max() - wall.min() > 10


def test_register_depth_rounds_to_the_nearest_colour_pixel():
    # A 10.6 px shift: depth column 100 lands at colour u = 110.6, whose nearest pixel centre is 111.
    shift = 10.6
    depth = np.full((H, W), 1000, np.uint16)
    depth[:, 100] = 1001  # a marker column (1 mm further moves it only 0.01 px)
    ext = Extrinsics(np.eye(3), [shift / COLOR.fx, 0.0, 0.0])
    out = register_depth(depth, COLOR, COLOR, ext, 0.001)
    assert np.nonzero(out[240] == 1001)[0].tolist() == [111]
    assert np.nonzero(out[240])[0].min() == 11  # colour column 10 (centre 10 < 10.1) gets nothing
    assert (out[:, 11:] > 0).all()  # same resolution: no holes


def test_register_depth_without_valid_depth_is_empty():
    out = register_depth(np.zeros((424, 512), np.uint16), KINECT_DEPTH, KINECT_COLOR, KINECT_EXT, 0.001)
    assert out.shape == (540, 960) and not out.any()


def camera_yaml(color=KINECT_COLOR, depth=KINECT_DEPTH, ext=KINECT_EXT, **extra) -> dict:
    doc = {"color": color.to_dict(), "depth_scale": 0.001}
    if depth is not None:
        doc["depth"] = depth.to_dict()
    if ext is not None:
        doc["depth_to_color"] = {"rotation": ext.rotation.tolist(), "translation": ext.translation.tolist()}
    doc.update(extra)
    return doc


def write_folder(folder: Path, camera: dict, stems=("000000", "000001", "000002"), layout="subfolders",
                 depth_ext=".png", color=None, depth=None) -> Path:
    """Frames of `camera`'s sizes: a plain colour image per frame and the plane-and-box scene (or given arrays)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "camera.yaml").write_text(yaml.safe_dump(camera))
    cw, ch = camera["color"]["width"], camera["color"]["height"]
    registered = "depth" not in camera or camera.get("depth_registered")
    dw, dh = (cw, ch) if registered else (camera["depth"]["width"], camera["depth"]["height"])
    if depth is None:
        depth = scene_depth(KINECT_DEPTH) if (dw, dh) == (512, 424) else np.full((dh, dw), 1000, np.uint16)
    for i, stem in enumerate(stems):
        rgb = color if color is not None else np.full((ch, cw, 3), (200, 40 + i, 10), np.uint8)
        if layout == "subfolders":
            cpath, dpath = folder / "color" / f"{stem}.png", folder / "depth" / f"{stem}{depth_ext}"
        else:
            cpath, dpath = folder / f"{stem}_color.png", folder / f"{stem}_depth{depth_ext}"
        cpath.parent.mkdir(exist_ok=True)
        dpath.parent.mkdir(exist_ok=True)
        cv2.imwrite(str(cpath), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        if depth_ext == ".npy":
            np.save(dpath, depth)
        else:
            cv2.imwrite(str(dpath), depth)
    return folder


@pytest.mark.slow
def test_folder_source_registers_depth_and_keeps_order(tmp_path):
    folder = write_folder(tmp_path / "kinect", camera_yaml(fps=15), stems=("000002", "000000", "000001"))
    source = FolderSource(folder)
    frames = read_all(source)
    assert [f.index for f in frames] == [0, 1, 2]
    assert [int(f.color[0, 0, 1]) for f in frames] == [41, 42, 40]  # sorted by stem, not by writing order
    assert [f.timestamp_s for f in frames] == pytest.approx([0.0, 1 / 15, 2 / 15])
    f = frames[0]
    assert f.color.shape == (540, 960, 3) and tuple(f.color[10, 10]) == (200, 41, 10)  # RGB, not BGR
    assert f.depth.shape == (540, 960) and f.depth_scale == 0.001
    assert f.intrinsics == KINECT_COLOR and f.depth_intrinsics == KINECT_DEPTH
    np.testing.assert_allclose(f.depth_to_color.translation, [0.052, 0.0015, -0.002])
    want = register_depth(scene_depth(KINECT_DEPTH), KINECT_DEPTH, KINECT_COLOR, KINECT_EXT, 0.001)
    np.testing.assert_array_equal(f.depth, want)
    assert source.info["kind"] == "folder" and source.info["depth_registered"] is False
    assert source.info["frames"] == 3 and source.info["timestamps"] == "15 fps"
    assert source.timings_ms["decode"] > 0 and source.timings_ms["align"] > 0


def test_folder_with_suffix_layout_npy_depth_mirror_and_timestamps(tmp_path):
    intr = CameraIntrinsics(64, 48, 60.0, 60.0, 31.5, 23.5)
    color = np.zeros((48, 64, 3), np.uint8)
    color[:, :8] = (255, 0, 0)  # red on the left of the mirrored image ...
    depth = np.full((48, 64), 900.4, np.float32)
    depth[:, :8] = np.nan  # ... and a hole there
    camera = camera_yaml(color=intr, depth=intr, ext=None, mirror=True, timestamps="times.txt", depth_scale=0.0005)
    folder = write_folder(tmp_path / "flat", camera, stems=("a", "b"), layout="suffixes", depth_ext=".npy",
                          color=color, depth=depth)
    (folder / "times.txt").write_text("10.0\n10.25\n")
    source = FolderSource(folder)
    frames = read_all(source)
    assert source.info["layout"].startswith("<stem>_color") and source.info["depth_registered"] is True
    assert [f.timestamp_s for f in frames] == [10.0, 10.25]
    f = frames[1]
    assert (f.color[:, 56:] == (255, 0, 0)).all() and not f.color[:, :56].any()  # ... lands on the right
    assert (f.depth[:, 56:] == 0).all() and (f.depth[:, :56] == 900).all()
    assert f.depth_mm()[0, 0] == pytest.approx(450.0)


def test_folder_frames_come_in_natural_name_order(tmp_path):
    intr = CameraIntrinsics(64, 48, 60.0, 60.0, 31.5, 23.5)
    folder = write_folder(tmp_path / "order", camera_yaml(color=intr, depth=None, ext=None),
                          stems=("frame10", "frame2", "frame1"))  # written in this order: green 40, 41, 42
    assert [int(f.color[0, 0, 1]) for f in read_all(FolderSource(folder))] == [42, 41, 40]


def test_folder_already_registered_skips_registration(tmp_path):
    intr = CameraIntrinsics(64, 48, 60.0, 60.0, 31.5, 23.5)
    depth = np.arange(48 * 64, dtype=np.uint16).reshape(48, 64)
    camera = camera_yaml(color=intr, depth=KINECT_DEPTH, depth_registered=True)
    folder = write_folder(tmp_path / "reg", camera, stems=("0",), depth=depth)
    (frame,) = read_all(FolderSource(folder))
    np.testing.assert_array_equal(frame.depth, depth)


def test_real_kinect_v1_frame_through_the_folder_source(shared_data, tmp_path):
    tum = shared_data / "rgbd" / "tum_kinect1"
    folder = tmp_path / "tum"
    folder.mkdir()
    for name in ("TUM_color.png", "TUM_depth.png"):
        os.symlink(tum / name, folder / name)
    k = json.loads((tum / "camera_primesense.json").read_text())
    m = np.array(k["intrinsic_matrix"]).reshape(3, 3).T  # stored column-major
    intr = {"width": k["width"], "height": k["height"],
            "fx": float(m[0, 0]), "fy": float(m[1, 1]), "cx": float(m[0, 2]), "cy": float(m[1, 2])}
    (folder / "camera.yaml").write_text(yaml.safe_dump(
        {"color": intr, "depth_scale": 1 / 5000, "depth_registered": True}))
    source = FolderSource(folder)
    (frame,) = read_all(source)
    raw = cv2.imread(str(tum / "TUM_depth.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(frame.depth, raw)
    assert frame.intrinsics == CameraIntrinsics(640, 480, 525.0, 525.0, 319.5, 239.5)
    holes = (frame.depth == 0).mean()
    assert 0.15 < holes < 0.25  # PROVENANCE: about 19 % holes
    z = frame.depth_mm()[frame.depth > 0]
    assert 400 < np.median(z) < 4000  # an indoor scene, metres away
    assert frame.depth_mm()[raw > 0][0] == pytest.approx(raw[raw > 0][0] / 5.0)
    bgr = cv2.imread(str(tum / "TUM_color.png"), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(frame.color, bgr[..., ::-1])


def test_missing_folder_and_missing_camera_file(tmp_path):
    with pytest.raises(SourceError, match="frame folder not found"):
        FolderSource(tmp_path / "nowhere")
    folder = write_folder(tmp_path / "nocam", camera_yaml())
    (folder / "camera.yaml").unlink()
    with pytest.raises(SourceError, match="no camera.yaml in"):
        FolderSource(folder)


def test_malformed_camera_yaml(tmp_path):
    folder = write_folder(tmp_path / "bad", camera_yaml())
    (folder / "camera.yaml").write_text("color: {width: 960, height: [540\n")
    with pytest.raises(SourceError, match=r"is not valid YAML \(line \d+\)"):
        FolderSource(folder)
    (folder / "camera.yaml").write_text("- just\n- a list\n")
    with pytest.raises(SourceError, match="expected a mapping"):
        FolderSource(folder)
    broken = camera_yaml()
    del broken["color"]["fx"]
    broken["depth_scale"] = -1
    broken["colour_gain"] = 2
    (folder / "camera.yaml").write_text(yaml.safe_dump(broken))
    with pytest.raises(SourceError) as err:
        FolderSource(folder)
    message = str(err.value)
    assert "color.fx: Field required" in message and "depth_scale" in message
    assert "colour_gain: unknown option" in message


def test_camera_yaml_rotation_must_be_a_rotation(tmp_path):
    camera = camera_yaml()
    camera["depth_to_color"]["rotation"] = [[1, 0, 0], [0, 2, 0], [0, 0, 1]]
    with pytest.raises(SourceError, match="depth_to_color: extrinsics: rotation is not orthonormal"):
        FolderSource(write_folder(tmp_path / "rot", camera))


def test_folder_without_frames(tmp_path):
    folder = tmp_path / "empty"
    (folder / "color").mkdir(parents=True)
    (folder / "depth").mkdir()
    (folder / "camera.yaml").write_text(yaml.safe_dump(camera_yaml()))
    with pytest.raises(SourceError, match="no frames in"):
        FolderSource(folder)


def test_folder_with_mismatched_pairs(tmp_path):
    folder = write_folder(tmp_path / "pairs", camera_yaml(), stems=("000000", "000001", "000002"))
    (folder / "depth" / "000001.png").unlink()
    (folder / "depth" / "000009.png").write_bytes((folder / "depth" / "000000.png").read_bytes())
    with pytest.raises(SourceError, match=r"mismatched pairs .*1 colour images without depth \(000001\); "
                                          r"1 depth images without colour \(000009\)"):
        FolderSource(folder)


def test_folder_with_two_files_for_one_frame(tmp_path):
    folder = write_folder(tmp_path / "dup", camera_yaml(), stems=("000000",))
    np.save(folder / "depth" / "000000.npy", scene_depth(KINECT_DEPTH))
    with pytest.raises(SourceError, match="two files for frame '000000'"):
        FolderSource(folder)


def test_folder_with_wrong_image_sizes(tmp_path):
    folder = write_folder(tmp_path / "size", camera_yaml(), stems=("000000", "000001"))
    cv2.imwrite(str(folder / "color" / "000001.png"), np.zeros((480, 640, 3), np.uint8))
    source = FolderSource(folder)
    frames = []
    with pytest.raises(SourceError, match=r"000001.png is 640x480 but the colour camera is 960x540 in camera.yaml"):
        for frame in source.frames():
            frames.append(frame)
    assert len(frames) == 1  # what came before the bad pair is kept
    cv2.imwrite(str(folder / "color" / "000001.png"), np.zeros((540, 960, 3), np.uint8))
    cv2.imwrite(str(folder / "depth" / "000001.png"), np.zeros((480, 640), np.uint16))
    with pytest.raises(SourceError, match=r"is 640x480 but the depth camera is 512x424"):
        read_all(FolderSource(folder))


def test_folder_with_unreadable_images(tmp_path):
    folder = write_folder(tmp_path / "junk", camera_yaml(), stems=("000000",))
    (folder / "color" / "000000.png").write_bytes(b"not a png")
    with pytest.raises(SourceError, match="cannot read colour image .*000000.png"):
        read_all(FolderSource(folder))
    write_folder(folder, camera_yaml(), stems=("000000",))
    cv2.imwrite(str(folder / "depth" / "000000.png"), np.zeros((424, 512), np.uint8))
    with pytest.raises(SourceError, match="must be a 1-channel 16-bit PNG, got uint8"):
        read_all(FolderSource(folder))


# --- open_source -----------------------------------------------------------------------------------------


def test_open_source_picks_the_source_from_the_input(recording, tmp_path):
    assert isinstance(open_source("live"), LiveSource)  # nothing is opened until it is entered
    assert isinstance(open_source(str(recording)), RecordingSource)
    folder = write_folder(tmp_path / "f", camera_yaml(), stems=("0",))
    assert isinstance(open_source(str(folder)), FolderSource)
    with pytest.raises(SourceError, match=r"^input not found: .*row9.db3 \(expected .*a RealSense recording"):
        open_source(str(tmp_path / "row9.db3"))
    video = tmp_path / "row1.mp4"
    video.write_bytes(b"\x00" * 10)
    with pytest.raises(SourceError, match=r"unsupported input '.mp4'.*folder.*'live'.*\(\.db3 or \.bag\)"):
        open_source(str(video))


def test_a_recording_the_sdk_kept_short_is_an_error_not_a_short_scene(tmp_path, monkeypatch):
    """The SDK's recorder drops frames handed to it faster than it stores them, without a word: the writer
    counts the closed file and says so."""
    import fieldsize.sources.realsense as realsense

    counted = []

    def fewer(path):
        counted.append(realsense._check_recording_file(Path(path)))
        return counted[-1] - 2  # as if the recorder had dropped two

    monkeypatch.setattr(realsense, "recorded_color_frames", fewer)
    with pytest.raises(SourceError, match=r"kept 3 of the 5 frames written"):
        write_recording(tmp_path / "short.db3", 5)
    assert counted == [5]  # the file itself held every frame


def test_a_written_recording_holds_every_frame_written(tmp_path):
    from fieldsize.sources.realsense import recorded_color_frames

    path = write_recording(tmp_path / "all.db3", 12)
    assert recorded_color_frames(path) == 12
