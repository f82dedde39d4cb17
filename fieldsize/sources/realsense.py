"""RealSense input: recordings (.db3, ROS1 .bag) played back without frame loss, and live D4xx cameras.

Both go through the same frame building: depth is aligned to colour with `rs.align`, colour is turned
into RGB whatever the stream format, and the intrinsics, extrinsic and depth units come from the
stream profiles and the depth sensor. pyrealsense2 is imported only when a source is opened, so the
package imports on machines without libusb.
"""

from __future__ import annotations

import re
import sqlite3
import struct
import time
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pydantic import Field

from fieldsize.errors import NoCameraError, SourceError
from fieldsize.sources.base import Source, SourceOptions
from fieldsize.lazy import lazy_module
from fieldsize.types import CameraIntrinsics, Extrinsics, Frame

if TYPE_CHECKING:
    import cv2
    import numpy as np
else:  # loaded on first use: resolving an input (accepts) must not load them
    cv2 = lazy_module("cv2", globals(), "cv2")
    np = lazy_module("numpy", globals(), "np")

RECORDING_SUFFIXES = (".db3", ".bag")
COLOR_FORMATS = ("rgb8", "bgr8", "rgba8", "bgra8", "yuyv", "uyvy", "y8", "mjpeg")
_POLL_MS = 20  # how long one wait for a played-back frame lasts before the playback status is checked
_DRAIN_MS = 100  # the last wait, once the file is read to its end
_STALL_S = 10.0  # a playback that neither delivers nor stops for this long is reported as stalled
_LIVE_TIMEOUT_MS = 5000


def _rs() -> Any:
    try:
        import pyrealsense2 as rs
    except ImportError as exc:  # missing libusb is the usual cause
        raise SourceError(f"pyrealsense2 is not usable: {exc}") from None
    return rs


def _float32_clean(value: float) -> float:
    """The SDK stores floats as float32: 0.001 comes back as 0.0010000000474974513. Keep 7 digits."""
    return float(f"{value:.7g}")


_BYTES_PER_PIXEL = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "yuyv": 2, "uyvy": 2, "y8": 1}


def color_to_rgb(buffer: np.ndarray, fmt: str, width: int, height: int) -> np.ndarray:
    """A colour frame's pixels in stream format `fmt` (one of COLOR_FORMATS) -> an RGB uint8 copy (h, w, 3)."""
    if fmt not in COLOR_FORMATS:
        raise SourceError(f"colour stream format '{fmt}' is not supported (supported: {', '.join(COLOR_FORMATS)})")
    data = np.ascontiguousarray(buffer).view(np.uint8).reshape(-1)  # the SDK shows yuyv as uint16 pixels
    if fmt == "mjpeg":
        bgr = cv2.imdecode(data, cv2.IMREAD_COLOR)
        if bgr is None or bgr.shape[:2] != (height, width):
            raise SourceError(f"a colour frame's MJPEG data could not be decoded as {width}x{height}")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    channels = _BYTES_PER_PIXEL[fmt]
    if data.size != width * height * channels:
        raise SourceError(f"a {fmt} colour frame holds {data.size} bytes, not the {width}x{height}x{channels} expected")
    pixels = data.reshape(height, width, channels)
    if fmt in ("yuyv", "uyvy"):
        return cv2.cvtColor(pixels, cv2.COLOR_YUV2RGB_YUYV if fmt == "yuyv" else cv2.COLOR_YUV2RGB_UYVY)
    if fmt == "y8":
        return np.repeat(pixels, 3, axis=2)
    # Copies: the SDK reuses its frame buffers.
    if fmt in ("rgb8", "rgba8"):
        return pixels[..., :3].copy()
    return pixels[..., 2::-1].copy()  # bgr8, bgra8


def _intrinsics(rs_intr: Any) -> CameraIntrinsics:
    return CameraIntrinsics(
        width=int(rs_intr.width),
        height=int(rs_intr.height),
        fx=float(rs_intr.fx),
        fy=float(rs_intr.fy),
        cx=float(rs_intr.ppx),
        cy=float(rs_intr.ppy),
        coeffs=tuple(float(c) for c in rs_intr.coeffs),
    )


def _describe_streams(profiles: list[Any]) -> list[dict[str, Any]]:
    streams = []
    for s in profiles:
        entry: dict[str, Any] = {"stream": s.stream_type().name, "format": s.format().name, "fps": int(s.fps())}
        if s.is_video_stream_profile():
            v = s.as_video_stream_profile()
            entry.update(width=int(v.width()), height=int(v.height()))
        streams.append(entry)
    return streams


def _streams_text(streams: list[dict[str, Any]]) -> str:
    described = [f"{s['stream']} {s.get('width', '?')}x{s.get('height', '?')} {s['format']}" for s in streams]
    return ", ".join(described) or "none"


def _camera_numbers(intr: CameraIntrinsics) -> tuple[float, ...]:
    return (intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy, *intr.coeffs)


@dataclass(frozen=True)
class StreamModel:
    """What every frame of one stream pair shares: camera models, the depth-to-colour extrinsic, depth units."""

    color: CameraIntrinsics
    depth: CameraIntrinsics
    depth_to_color: Extrinsics
    depth_scale: float
    depth_fps: int
    color_distortion_model: str
    depth_distortion_model: str

    @classmethod
    def from_streams(cls, rs: Any, device: Any, profiles: list[Any]) -> StreamModel:
        """From a device and its enabled stream profiles (a pipeline's, or a played-back file's)."""
        by_kind = {p.stream_type(): p for p in reversed(profiles)}  # the first of each kind
        for needed in (rs.stream.depth, rs.stream.color):
            if needed not in by_kind:
                found = _streams_text(_describe_streams(profiles))
                raise SourceError(f"no {needed.name} stream (streams found: {found})")
        color_profile = by_kind[rs.stream.color].as_video_stream_profile()
        depth_profile = by_kind[rs.stream.depth].as_video_stream_profile()
        if color_profile.format().name not in COLOR_FORMATS:
            raise SourceError(
                f"colour stream format '{color_profile.format().name}' is not supported "
                f"(supported: {', '.join(COLOR_FORMATS)})"
            )
        if depth_profile.format() != rs.format.z16:
            raise SourceError(f"depth stream format '{depth_profile.format().name}' is not supported (needs z16)")
        ci, di = color_profile.get_intrinsics(), depth_profile.get_intrinsics()
        ext = depth_profile.get_extrinsics_to(color_profile)
        rotation = np.array(ext.rotation, dtype=np.float64).reshape(3, 3).T  # librealsense stores column-major
        try:
            depth_scale = device.first_depth_sensor().get_depth_scale()
        except RuntimeError as exc:
            raise SourceError(f"the depth sensor reports no depth units: {exc}") from None
        return cls(
            color=_intrinsics(ci),
            depth=_intrinsics(di),
            depth_to_color=Extrinsics(rotation, np.array(ext.translation, dtype=np.float64)),
            depth_scale=_float32_clean(depth_scale),
            depth_fps=int(depth_profile.fps()),
            color_distortion_model=ci.model.name,
            depth_distortion_model=di.model.name,
        )

    @cached_property
    def depth_is_aligned(self) -> bool:
        """Depth already in the colour camera (one imager, e.g. a D405 at equal resolutions)?

        rs.align is skipped then: at a one-to-one pixel scale its rounding leaves empty rows and columns.
        """
        return (
            np.allclose(self.depth_to_color.rotation, np.eye(3), atol=1e-6)
            and np.allclose(self.depth_to_color.translation, 0.0, atol=1e-6)
            and np.allclose(_camera_numbers(self.depth), _camera_numbers(self.color))
        )

    def to_info(self) -> dict[str, Any]:
        return {
            "color_intrinsics": {**self.color.to_dict(), "model": self.color_distortion_model},
            "depth_intrinsics": {**self.depth.to_dict(), "model": self.depth_distortion_model},
            "depth_to_color": self.depth_to_color.to_dict(),
            "depth_scale": self.depth_scale,
            "depth_aligned_by": "none (already aligned)" if self.depth_is_aligned else "rs.align",
        }


def _device_info(rs: Any, device: Any) -> dict[str, Any]:
    info: dict[str, Any] = {}
    for key, field in (
        ("device", rs.camera_info.name),
        ("serial", rs.camera_info.serial_number),
        ("firmware", rs.camera_info.firmware_version),
        ("product_line", rs.camera_info.product_line),
    ):
        info[key] = device.get_info(field) if device.supports(field) else None
    return info


class FrameBuilder:
    """Turns one `rs.composite_frame` into a `Frame`, aligning depth to colour; shared by playback and live."""

    def __init__(self, rs: Any, model: StreamModel, source: Source) -> None:
        self._align = rs.align(rs.stream.color)
        self._model = model
        self._source = source
        self.first_timestamp_ms: float | None = None

    def build(self, frameset: Any, index: int) -> Frame:
        """The frame of a set that holds a colour and a depth frame; its time is the colour frame's."""
        t0 = time.perf_counter()
        aligned = frameset if self._model.depth_is_aligned else self._align.process(frameset)
        color, depth = aligned.get_color_frame(), aligned.get_depth_frame()
        t1 = time.perf_counter()
        if not color or not depth:
            raise SourceError(f"frame {index}: a frameset without {'colour' if not color else 'depth'}")
        m = self._model
        rgb = color_to_rgb(
            np.asanyarray(color.get_data()), color.get_profile().format().name, m.color.width, m.color.height
        )
        depth_units = np.asanyarray(depth.get_data()).reshape(m.color.height, m.color.width).copy()
        timestamp_ms = float(color.get_timestamp())
        if self.first_timestamp_ms is None:
            self.first_timestamp_ms = timestamp_ms
        t2 = time.perf_counter()
        self._source._add_time("align", (t1 - t0) * 1000.0)
        self._source._add_time("decode", (t2 - t1) * 1000.0)
        return Frame(
            index=index,
            timestamp_s=(timestamp_ms - self.first_timestamp_ms) / 1000.0,
            color=rgb,
            depth=depth_units,
            depth_scale=m.depth_scale,
            intrinsics=m.color,
            depth_intrinsics=m.depth,
            depth_to_color=m.depth_to_color,
        )


def _check_recording_file(path: Path) -> int | None:
    """Catch what the SDK reports badly (wrong file, cut file) before it opens the file.

    Returns how many colour frames a .db3 holds (None for .bag), to tell a complete playback from one
    the SDK ended early on a damaged frame: it stops silently there.
    """
    if not path.is_file():
        raise SourceError(f"recording is not a file: {path}")
    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(100)
    if path.suffix.lower() == ".bag":
        if not head.startswith(b"#ROSBAG V2.0\n"):
            raise SourceError(f"not a RealSense recording (no ROS bag header): {path}")
        return None
    if not head.startswith(b"SQLite format 3\x00") or len(head) < 100:
        raise SourceError(f"not a RealSense recording (no SQLite header, {size} bytes): {path}")
    page_size = struct.unpack(">H", head[16:18])[0]
    page_size = 65536 if page_size == 1 else page_size
    pages = struct.unpack(">I", head[28:32])[0]
    if pages and size < pages * page_size:
        raise SourceError(f"recording is truncated ({size} of {pages * page_size} bytes): {path}")
    try:
        with sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro&immutable=1", uri=True) as db:
            topics = [name for (name,) in db.execute("SELECT name FROM topics")]
            (color_frames,) = db.execute(
                "SELECT COUNT(*) FROM messages JOIN topics ON messages.topic_id = topics.id "
                "WHERE topics.name LIKE '/device_%/sensor_%/Color_%/image/data%'"
            ).fetchone()
    except sqlite3.DatabaseError as exc:
        if "malformed" in str(exc):
            raise SourceError(f"recording is truncated or corrupt ({exc}): {path}") from None
        raise SourceError(f"not a RealSense recording ({exc}): {path}") from None
    if not any(t.startswith("/device_") for t in topics):
        raise SourceError(f"not a RealSense recording (an SQLite database without RealSense topics): {path}")
    return int(color_frames)


def recorded_color_frames(path: Path) -> int | None:
    """How many colour frames a .db3 recording holds (None for a .bag); SourceError if it is not one."""
    return _check_recording_file(Path(path))


_METADATA_TIMESTAMP = re.compile(rb"(?:^|;|\x00)timestamp=([-+0-9.eE]+);")


def _recorded_span_s(path: Path) -> float | None:
    """A .db3's own duration: its last frame's timestamp less its first, from the frames' metadata (colour,
    else depth). None for a .bag or when the metadata says nothing; the SDK's playback duration is the
    recorder's wall-clock time instead (for a synthetic recording, how long it took to write)."""
    if path.suffix.lower() != ".db3":
        return None
    try:
        with sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro&immutable=1", uri=True) as db:
            for stream in ("Color", "Depth"):
                ends = []
                for order in ("ASC", "DESC"):
                    row = db.execute(
                        "SELECT data FROM messages JOIN topics ON messages.topic_id = topics.id "
                        f"WHERE topics.name LIKE '/device_%/sensor_%/{stream}_%/image/metadata' "
                        f"ORDER BY messages.timestamp {order} LIMIT 1"
                    ).fetchone()
                    found = _METADATA_TIMESTAMP.search(bytes(row[0])) if row else None
                    if found:
                        ends.append(float(found.group(1)))
                if len(ends) == 2:
                    return max(0.0, (ends[1] - ends[0]) / 1000.0)  # metadata timestamps are in ms
    except (sqlite3.DatabaseError, ValueError):
        return None
    return None


def _duration_s(path: Path, playback: Any) -> float:
    span = _recorded_span_s(path)
    return span if span is not None else playback.get_duration().total_seconds()


def _playback_error(exc: RuntimeError, path: Path) -> SourceError:
    text = str(exc).split("Reason: ", 1)[-1].strip()
    if "malformed" in text:
        return SourceError(f"recording is truncated or corrupt: {path} ({text})")
    if "not a database" in text or "version line" in text or "SQL logic error" in text:
        return SourceError(f"not a RealSense recording: {path} ({text})")
    return SourceError(f"cannot play recording {path}: {text}")


class FramesetPairer:
    """Completes the syncer's output into framesets that hold both a colour and a depth frame.

    The syncer passes a stream's frames on alone until it has seen every stream once, so a recording's
    first depth and colour frames arrive as two single-frame sets. They are joined here (a processing
    block allocating a composite frame, which is what `rs.align` takes) when their timestamps are within
    half a depth frame period, so that every colour frame gets its depth.
    """

    def __init__(self, rs: Any, depth_fps: int) -> None:
        self._tolerance_ms = 500.0 / max(depth_fps, 1)
        self._last_depth: Any = None
        self._pending_color: Any = None
        self._other: Any = None
        self._block = rs.processing_block(self._combine)
        self._joined = rs.frame_queue(1, keep_frames=True)
        self._block.start(self._joined)
        self.unpaired_color = 0

    def _combine(self, frame: Any, source: Any) -> None:
        source.frame_ready(source.allocate_composite_frame([frame, self._other]))

    def _join(self, color: Any, depth: Any) -> Any:
        self._other = depth
        self._block.invoke(color)
        self._other = None
        return self._joined.wait_for_frame(_LIVE_TIMEOUT_MS).as_frameset()

    def _close_in_time(self, color: Any, depth: Any) -> bool:
        return abs(color.get_timestamp() - depth.get_timestamp()) <= self._tolerance_ms

    def push(self, frameset: Any) -> list[Any]:
        """The complete framesets this one finishes, in order (none, one, or two)."""
        color, depth = frameset.get_color_frame(), frameset.get_depth_frame()
        out = []
        if depth and self._pending_color is not None:
            out.append(self._join(self._pending_color, depth))
            self._pending_color = None
        if depth:
            self._last_depth = depth
            if color:
                out.append(frameset)
        elif color:
            if self._last_depth is not None and self._close_in_time(color, self._last_depth):
                out.append(self._join(color, self._last_depth))
            else:
                if self._pending_color is not None:
                    self.unpaired_color += 1
                self._pending_color = color
        return out

    def finish(self) -> list[Any]:
        """At the end of the file: a colour frame still waiting gets the last depth frame, if any."""
        pending, self._pending_color = self._pending_color, None
        if pending is None:
            return []
        if self._last_depth is None:
            self.unpaired_color += 1
            return []
        return [self._join(pending, self._last_depth)]


class RecordingSource(Source):
    """Plays a RealSense recording (.db3 or ROS1 .bag) as fast as it decodes, every frame, in order.

    The file's device is loaded directly and put in non-real-time mode and paused before its sensors
    start, so the SDK waits for each frame to be taken and none is played (and lost) before reading
    begins. (`pipeline.start` on a file starts real-time playback at once: on short synthetic files
    it loses the first frames, or all of them.) `info` is filled when the source is opened.
    """

    kind = "realsense-recording"
    accepts_description = "a RealSense recording (.db3 or .bag)"
    replayable = True

    @classmethod
    def accepts(cls, spec: str) -> bool:
        path = Path(spec).expanduser()
        return path.suffix.lower() in RECORDING_SUFFIXES and path.is_file()

    @classmethod
    def from_spec(cls, spec: str, config: SourceOptions) -> RecordingSource:
        return cls(Path(spec).expanduser())

    def __init__(self, path: str | Path) -> None:
        super().__init__()
        self.path = Path(path)
        if not self.path.exists():
            raise SourceError(f"recording not found: {self.path}")
        if self.path.suffix.lower() not in RECORDING_SUFFIXES:
            raise SourceError(f"a RealSense recording must be .db3 or .bag, not '{self.path.suffix}': {self.path}")
        self.info["path"] = str(self.path)
        self._sensors: list[Any] = []
        self._playback: Any = None
        self._syncer: Any = None
        self._builder: FrameBuilder | None = None
        self._expected_frames: int | None = None

    @property
    def is_open(self) -> bool:
        return self._builder is not None

    def open(self) -> None:
        if self.is_open:
            return
        self._expected_frames = _check_recording_file(self.path)
        rs = self._rs = _rs()
        try:
            device = rs.context().load_device(str(self.path))
            playback = self._playback = device.as_playback()
            playback.set_real_time(False)
            playback.pause()
            sensors = device.query_sensors()
            profiles = [p for sensor in sensors for p in sensor.get_stream_profiles()]
            model = StreamModel.from_streams(rs, device, profiles)
            syncer = self._syncer = rs.syncer(2)
            wanted = (rs.stream.depth, rs.stream.color)  # infrared and IMU streams are not decoded
            for sensor in sensors:
                played = [p for p in sensor.get_stream_profiles() if p.stream_type() in wanted]
                if played:
                    sensor.open(played)
                    self._sensors.append(sensor)
            for sensor in self._sensors:
                sensor.start(syncer)
        except SourceError as exc:
            self.close()
            raise SourceError(f"{self.path}: {exc}") from None
        except RuntimeError as exc:
            self.close()
            raise _playback_error(exc, self.path) from None
        self.info.update(_device_info(rs, device))
        self.info.update(
            streams=_describe_streams(profiles),
            # The frames' own span; a .bag (or a .db3 without frame metadata) gives the SDK's figure.
            duration_s=_duration_s(self.path, playback),
            recorded_color_frames=self._expected_frames,
            **model.to_info(),
        )
        self._pairer = FramesetPairer(rs, model.depth_fps)
        self._builder = FrameBuilder(rs, model, self)
        playback.resume()

    def close(self) -> None:
        if self._sensors:
            # A non-real-time playback waits until its frames are taken, so stopping it mid-file would
            # wait forever: pause its reader, then take the frames already queued. (Switching it to real
            # time instead still deadlocked the SDK's stop in 4 of 20 closes at random frames; pausing in
            # none of 20: /tmp-free script in the closing note of issue 12.)
            try:
                self._playback.pause()
                while self._syncer.poll_for_frames():
                    pass
            except RuntimeError:
                pass  # the device is gone already; stopping below is all that is left
        for sensor in self._sensors:
            for step in (sensor.stop, sensor.close):
                try:
                    step()
                except RuntimeError:
                    pass  # not started, or already stopped by the SDK at the end of the file
        self._sensors = []
        self._builder = None

    def frames(self) -> Iterator[Frame]:
        opened_here = not self.is_open
        self.open()
        try:
            yield from self._play()
        finally:
            if opened_here:
                self.close()

    def _next_frameset(self) -> Any | None:
        """The syncer's next frameset, or None at the end of the file."""
        rs = self._rs
        waited_since = time.perf_counter()
        while True:
            ok, frameset = self._syncer.try_wait_for_frames(_POLL_MS)
            if ok:
                return frameset
            if self._playback.current_status() == rs.playback_status.stopped:
                # The reader has finished; a last frame may still be on its way through the syncer.
                ok, frameset = self._syncer.try_wait_for_frames(_DRAIN_MS)
                return frameset if ok else None
            if time.perf_counter() - waited_since > _STALL_S:
                raise SourceError(f"playback stalled: no frame for {_STALL_S:.0f} s")

    def _complete_framesets(self) -> Iterator[Any]:
        while True:
            t0 = time.perf_counter()
            frameset = self._next_frameset()
            if frameset is None:
                yield from self._pairer.finish()
                return
            self._add_time("decode", (time.perf_counter() - t0) * 1000.0)  # the end-of-file wait is not decoding
            if frameset.get_color_frame():
                self._color_frames += 1
            yield from self._pairer.push(frameset)

    def _play(self) -> Iterator[Frame]:
        assert self._builder is not None
        index = 0
        last_s = 0.0
        self._color_frames = 0
        framesets = self._complete_framesets()
        while True:
            try:
                frameset = next(framesets, None)
                if frameset is None:
                    break
                frame = self._builder.build(frameset, index)
                if index and frame.timestamp_s <= last_s:
                    # Tracking and the camera-motion estimate divide by the time between frames; a clock
                    # that repeats or runs back means a damaged file, which the SDK plays without a word.
                    raise SourceError(
                        f"frame {index}'s time {frame.timestamp_s:.6f} s is not after frame {index - 1}'s "
                        f"{last_s:.6f} s (the recording's clock runs backwards)"
                    )
                last_s = frame.timestamp_s
            except (RuntimeError, SourceError) as exc:  # the SDK failed mid-file, or the playback stalled
                raise SourceError(f"recording ended early after {index} frames: {self.path} ({exc})") from None
            if index == 0:
                self.info["first_timestamp_ms"] = self._builder.first_timestamp_ms
            index += 1
            self.info["frames_read"] = index
            yield frame
        self.info["frames_read"] = index
        self.info["unpaired_color_frames"] = self._pairer.unpaired_color
        if self._expected_frames is not None and self._color_frames < self._expected_frames:
            raise SourceError(
                f"recording is truncated or corrupt: it ended after {index} frames but holds "
                f"{self._expected_frames} colour frames: {self.path}"
            )


def _connected_serials(rs: Any) -> list[str]:
    return [d.get_info(rs.camera_info.serial_number) for d in rs.context().query_devices()]


def _require_camera(rs: Any, serial: str | None) -> None:
    serials = _connected_serials(rs)
    if not serials:
        raise NoCameraError("no RealSense camera connected (check the USB 3 cable, or use a recording instead)")
    if serial is not None and serial not in serials:
        raise NoCameraError(f"no RealSense camera with serial {serial} connected (connected: {', '.join(serials)})")


def _live_config(rs: Any, serial: str | None, width: int, height: int, fps: int) -> Any:
    cfg = rs.config()
    if serial is not None:
        cfg.enable_device(serial)
    cfg.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
    cfg.enable_stream(rs.stream.color, width, height, rs.format.rgb8, fps)
    return cfg


def _start_live(rs: Any, cfg: Any, width: int, height: int, fps: int) -> tuple[Any, Any]:
    pipeline = rs.pipeline()
    try:
        return pipeline, pipeline.start(cfg)
    except RuntimeError as exc:
        raise SourceError(f"cannot start the camera at {width}x{height} @ {fps} fps: {exc}") from None


class LiveSource(Source):
    """A connected RealSense D4xx: depth and colour at one resolution, depth aligned to colour.

    `frames` limits how many frames are yielded; None streams until the caller stops iterating.
    """

    kind = "realsense-live"
    accepts_description = "'live' for a connected RealSense camera"
    replayable = False

    class Config(SourceOptions):
        serial: str | None = Field(None, description="the camera's serial number (default: the only one connected)")
        width: int = Field(640, gt=0, description="colour and depth width (px)")
        height: int = Field(480, gt=0, description="colour and depth height (px)")
        fps: int = Field(30, gt=0, description="frames per second")
        frames: int | None = Field(None, gt=0, description="stop after this many frames (default: stream until stopped)")

    @classmethod
    def accepts(cls, spec: str) -> bool:
        return spec == "live"

    @classmethod
    def from_spec(cls, spec: str, config: Config) -> LiveSource:
        return cls(**config.model_dump())

    def __init__(
        self, serial: str | None = None, width: int = 640, height: int = 480, fps: int = 30, frames: int | None = None
    ) -> None:
        super().__init__()
        self.serial, self.width, self.height, self.fps, self.max_frames = serial, width, height, fps, frames
        self._pipeline: Any = None
        self._builder: FrameBuilder | None = None

    def open(self) -> None:
        if self._pipeline is not None:
            return
        rs = _rs()
        _require_camera(rs, self.serial)
        pipeline, profile = _start_live(rs, _live_config(rs, self.serial, self.width, self.height, self.fps),
                                        self.width, self.height, self.fps)
        try:
            model = StreamModel.from_streams(rs, profile.get_device(), profile.get_streams())
        except SourceError:
            pipeline.stop()
            raise
        self.info.update(_device_info(rs, profile.get_device()))
        self.info.update(streams=_describe_streams(profile.get_streams()), **model.to_info())
        self._pipeline = pipeline
        self._builder = FrameBuilder(rs, model, self)

    def close(self) -> None:
        if self._pipeline is not None:
            self._pipeline.stop()
            self._pipeline = None

    def frames(self) -> Iterator[Frame]:
        opened_here = self._pipeline is None
        self.open()
        assert self._builder is not None
        try:
            index = 0
            while self.max_frames is None or index < self.max_frames:
                t0 = time.perf_counter()
                try:
                    frameset = self._pipeline.wait_for_frames(_LIVE_TIMEOUT_MS)
                except RuntimeError as exc:
                    raise SourceError(f"the camera stopped sending frames after {index} frames: {exc}") from None
                self._add_time("decode", (time.perf_counter() - t0) * 1000.0)
                if not (frameset.get_color_frame() and frameset.get_depth_frame()):
                    continue  # the pipeline's first sets, before both streams have started
                frame = self._builder.build(frameset, index)
                index += 1
                yield frame
        finally:
            if opened_here:
                self.close()


def record_live(
    out: str | Path,
    seconds: float | None = None,
    frames: int | None = None,
    serial: str | None = None,
    width: int = 640,
    height: int = 480,
    fps: int = 30,
) -> int:
    """Record a connected camera to a .db3 file; returns the number of framesets seen while recording.

    Stops after `seconds` or `frames`, whichever comes first; with neither, records until interrupted
    (Ctrl-C), and the file is closed properly either way.
    """
    out = Path(out)
    if out.suffix != ".db3":
        raise SourceError(
            f"recordings are written as .db3 (pyrealsense2 2.59 writes no .bag), not '{out.suffix}': {out}"
        )
    if seconds is not None and seconds <= 0 or frames is not None and frames <= 0:
        raise SourceError(f"recording length must be positive, got seconds={seconds}, frames={frames}")
    rs = _rs()
    _require_camera(rs, serial)
    out.parent.mkdir(parents=True, exist_ok=True)
    cfg = _live_config(rs, serial, width, height, fps)
    cfg.enable_record_to_file(str(out))
    pipeline, _ = _start_live(rs, cfg, width, height, fps)
    count = 0
    started = time.perf_counter()
    try:
        while (frames is None or count < frames) and (seconds is None or time.perf_counter() - started < seconds):
            try:
                pipeline.wait_for_frames(_LIVE_TIMEOUT_MS)
            except RuntimeError as exc:
                raise SourceError(f"the camera stopped sending frames after {count} frames: {exc}") from None
            count += 1
    finally:
        pipeline.stop()  # closes the recording
    return count
