"""DIR/recording.rrd: what the survey saw and measured, for the Rerun viewer and `fieldsize review`.

The only module that writes Rerun data. Layout (after Rerun's live_depth_sensor example), 3D in metres
in the colour camera frame (x right, y down, z forward), which is also `world`:

    world                           ViewCoordinates RDF (static)
    world/camera                    Pinhole of the colour camera (static, logged with the first frame)
    world/camera/calibration        TextDocument: JSON of intrinsics, depth intrinsics, extrinsics, depth scale (static)
    world/camera/image/color        EncodedImage, JPEG, every `color_every`-th frame; on the frames between,
                                    the media type alone (a few bytes: the viewer holds the last image, and
                                    readers that count frames by their colour row, such as rrd_read's
                                    summary, still see every frame)
    world/camera/image/depth        EncodedDepthImage, 16-bit PNG of the raw units (lossless), or with
                                    depth_format "raw" a DepthImage; meter = 1 / depth_scale; every
                                    `depth_every`-th frame (the viewer holds the last one in between)
    world/camera/image/detections   Boxes2D labelled "#7 tomato 54x61 mm" (track id when tracked, height x width
                                    like the CSV's column order), plus AnyValues height_mm, width_mm, depth_mm,
                                    confidence, flags and track_id (-1: none) per box, and world_x/y/z_mm
                                    when the survey has a mount (the world frame of fieldsize.world)
    world/fruit                     Points3D fruit centres (metres), radius = width / 2
    sizes/height_mm, sizes/width_mm Scalars: the frame's mean over the detections that have a size
    stats/detections                Scalars: detections in the frame
    fruits                          AnyValues, static, logged once at the end of a tracked survey (`finish`):
                                    the final fruit table (one entry per fruits.csv row; see `log_fruits`)

Per frame on the `frame` sequence timeline and the `time` timeline (the frame's timestamp, as a
duration in seconds); boxes, sizes and counts on every frame, whatever the image rates.

The stream is flushed to disk every `flush_every` frames and when the sink closes (the end of any
survey, interrupted or failed included), so a process killed outright (kill -9) loses at most the last
`flush_every - 1` frames of the recording. Why not every frame: rerun-sdk 0.41's file writer keeps an
index row for every chunk it writes until the footer (its RRD manifest, one column per timeline and
component, padded on every row), and each flush makes one chunk per entity; flushing every frame made
memory grow by about 22 KB per frame; every 30 frames, by 0.2 to 2.4 KB per frame (docs/benchmarks/memory.md).
Rerun's own batching thresholds are set out of the way so that chunks are cut only at these flushes. A
failed write cuts the file back to the end of the last complete flush and raises SinkError, saying how
many frames the file keeps.

Images are encoded ahead: `prepare(frame)`, which the survey's loop calls as a frame arrives, starts its
JPEG and PNG on a helper thread (OpenCV releases the GIL) while the frame is measured; `write` then logs
them, in the same order and with the same bytes as when it encodes them itself (without `prepare`). An
encoding error is raised by the `write` of that frame, as before.

Rerun saves into a FIFO that `_FileRelay` copies to the real file. Why: once rerun-sdk 0.41's own
file writer meets a write error (a full disk), every later flush, disconnect or garbage collection of
the stream can block forever, so the process could not even exit. Through the relay Rerun never sees
the error. Without os.mkfifo (Windows) Rerun writes the file itself.
"""

from __future__ import annotations

import collections

import functools
import json
import os
import select
import tempfile
import threading
import uuid
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Literal

import cv2
import numpy as np
import pyarrow as pa
import rerun as rr

from fieldsize.errors import SinkError
from fieldsize.fruit_table import Fruit
from fieldsize.sinks.output_files import open_output
from fieldsize.types import Flag, Frame, FrameResult

if TYPE_CHECKING:
    from fieldsize.profile import RecordingOptions
    from fieldsize.survey_end import SurveyEnd

DepthFormat = Literal["png", "raw"]
# The defaults of fieldsize.profile.RecordingOptions (kept equal: a test compares them).
COLOR_EVERY = 2
DEPTH_EVERY = 15
DEPTH_FORMAT: DepthFormat = "png"
FLUSH_EVERY = 30
PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]
# Chunks are cut at our flushes only (see the module docstring): no periodic tick, no size or row limit
# that `flush_every` frames of 640x480 (or much larger) images could reach.
_BATCHER_FLUSH_TICK_S = 24 * 3600.0
_BATCHER_FLUSH_BYTES = 1 << 30
_BATCHER_FLUSH_ROWS = 1 << 20

COLOR = "world/camera/image/color"
DEPTH = "world/camera/image/depth"
DETECTIONS = "world/camera/image/detections"
CAMERA = "world/camera"
CALIBRATION = "world/camera/calibration"
FRUIT = "world/fruit"
FUSED_FRUITS = "fruits"
ROW_MAP = "row/fruits"
HEIGHT_SERIES = "sizes/height_mm"
WIDTH_SERIES = "sizes/width_mm"
COUNT_SERIES = "stats/detections"
TARGET_POINTS = "world/calibration/target"
TARGET_IMAGE_POINTS = "world/camera/image/target"
TARGET_ROI = "world/camera/image/roi"
FALLBACK_RADIUS_M = 0.005  # for a fruit whose width is unknown


# A survey's detections carry a handful of distinct flag combinations; naming one walks every Flag.
_describe_flags = functools.lru_cache(maxsize=4096)(Flag.describe)


def box_label(class_name: str, height_mm: float, width_mm: float, track_id: int = -1) -> str:
    prefix = f"#{track_id} " if track_id >= 0 else ""
    if np.isfinite(height_mm) and np.isfinite(width_mm):
        return f"{prefix}{class_name} {height_mm:.0f}x{width_mm:.0f} mm"
    return f"{prefix}{class_name} (no size)"


def _world_columns(fruits: Sequence[Fruit]) -> dict[str, pa.Array]:
    if not fruits or any(f.world_center_mm is None for f in fruits):
        return {}
    return {f"world_{axis}_mm": pa.array([f.world_center_mm[k] for f in fruits], pa.float64())  # type: ignore[index]
            for k, axis in enumerate("xyz")}


def calibration_json(frame: Frame) -> str:
    return json.dumps(
        {
            "color_intrinsics": frame.intrinsics.to_dict(),
            "depth_intrinsics": frame.depth_intrinsics.to_dict() if frame.depth_intrinsics else None,
            "depth_to_color": frame.depth_to_color.to_dict() if frame.depth_to_color else None,
            "depth_scale_m": frame.depth_scale,
        },
        indent=2,
    )


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


class _FileRelay:
    """Copies what Rerun writes into a FIFO to `path`, while a Rerun flush or disconnect runs."""

    def __init__(self, path: Path) -> None:
        self._tmpdir = tempfile.TemporaryDirectory(prefix="fieldsize-rrd-")
        self.fifo = Path(self._tmpdir.name) / "stream.rrd"
        os.mkfifo(self.fifo)
        self._fd = os.open(self.fifo, os.O_RDONLY | os.O_NONBLOCK)  # before Rerun opens the writing end
        self._writer_open = True
        self.good_size = 0  # the file's size at the end of the last complete frame
        self.error: OSError | None = None  # the first write error; later bytes are discarded
        self.path = Path(path)
        try:
            self._file = os.fdopen(open_output(self.path), "wb")  # never through a symbolic link
        except (OSError, SinkError):
            self.close()
            raise

    def remove_fifo(self) -> None:
        self._tmpdir.cleanup()

    def run(self, action: Callable[[], None]) -> None:
        """Run `action` in a helper thread, copying the pipe until it returns; re-raise what it raised."""
        wake_read, wake_write = os.pipe()
        failure: list[BaseException] = []

        def target() -> None:
            try:
                action()
            except BaseException as exc:  # handed to the caller's thread below
                failure.append(exc)
            finally:
                os.write(wake_write, b"x")

        helper = threading.Thread(target=target, name="fieldsize-rrd-flush", daemon=True)
        helper.start()
        poller = select.poll()
        poller.register(wake_read, select.POLLIN)
        if self._writer_open:
            poller.register(self._fd, select.POLLIN)
        try:
            done = False
            while not done:
                for fd, _ in poller.poll():
                    if fd == wake_read:
                        done = True
                    elif not self._copy_available():
                        poller.unregister(self._fd)
            helper.join()
            self._copy_available()  # what Rerun wrote just before the action returned
        finally:
            if not helper.is_alive():  # else (Ctrl-C mid-flush) the helper still needs its wake pipe
                os.close(wake_read)
                os.close(wake_write)
        if failure:
            raise failure[0]
        if self.error is None:
            try:
                self._file.flush()
                self.good_size = self._file.tell()
            except OSError as exc:
                self.error = exc

    def _copy_available(self) -> bool:
        """Copy everything in the pipe; False once Rerun has closed its end."""
        while self._writer_open:
            try:
                data = os.read(self._fd, 1 << 20)
            except BlockingIOError:
                return True
            if not data:
                self._writer_open = False
            elif self.error is None:
                try:
                    self._file.write(data)
                except OSError as exc:
                    self.error = exc
        return False

    def close(self) -> None:
        file = getattr(self, "_file", None)
        if file is not None:
            try:
                if self.error is None:
                    file.flush()
                    os.fsync(file.fileno())
                file.close()
            except OSError as exc:
                self.error = self.error or exc
        if self.error is not None and file is not None:
            try:
                os.truncate(self.path, self.good_size)
            except OSError:
                pass  # nothing more can be done for a file that cannot be written at all
        os.close(self._fd)
        self._tmpdir.cleanup()


class RerunSink:
    """Streams FrameResults into an .rrd file. Opens the file on construction."""

    def __init__(
        self,
        path: str | Path,
        jpeg_quality: int = 85,
        log_depth: bool = True,
        application_id: str = "fieldsize",
        recording_id: str | None = None,
        flush_timeout_s: float = 10.0,
        color_every: int = COLOR_EVERY,
        depth_every: int = DEPTH_EVERY,
        depth_format: DepthFormat = DEPTH_FORMAT,
        flush_every: int = FLUSH_EVERY,
    ) -> None:
        if min(color_every, depth_every, flush_every) < 1:
            raise ValueError("color_every, depth_every and flush_every must be at least 1")
        if depth_format not in ("png", "raw"):
            raise ValueError(f"depth_format must be 'png' or 'raw', not {depth_format!r}")
        self.path = Path(path)
        self.jpeg_quality = int(jpeg_quality)
        self.log_depth = log_depth
        self.color_every = int(color_every)
        self.depth_every = int(depth_every)
        self.depth_format: DepthFormat = depth_format
        self.flush_every = int(flush_every)
        self.flush_timeout_s = flush_timeout_s
        self.recording_id = recording_id or str(uuid.uuid4())
        self.frames_written = 0  # logged to the stream; on disk after the next flush or close
        self.frames_flushed = 0  # on disk
        self._camera_logged = False
        self._encoder: ThreadPoolExecutor | None = None  # started by the first `prepare`
        # frames prepared and not yet written, in order: (frame, its frame number here, JPEG, PNG)
        self._ahead: collections.deque[tuple[Frame, int, Future[np.ndarray] | None, Future[bytes] | None]] = (
            collections.deque())
        self._relay: _FileRelay | None = None
        try:
            if hasattr(os, "mkfifo"):
                self._relay = _FileRelay(self.path)
            batcher = rr.ChunkBatcherConfig(
                flush_tick=_BATCHER_FLUSH_TICK_S, flush_num_bytes=_BATCHER_FLUSH_BYTES, flush_num_rows=_BATCHER_FLUSH_ROWS
            )
            rec = rr.RecordingStream(application_id, recording_id=self.recording_id, batcher_config=batcher)
            rec.save(self._relay.fifo if self._relay else self.path)
            if self._relay is not None:
                self._relay.remove_fifo()  # both ends are open; a killed process leaves nothing behind
        except (RuntimeError, OSError) as exc:
            if self._relay is not None:
                self._relay.close()
            raise SinkError(f"cannot write {self.path}: {_one_line(exc)}") from None
        self._rec: rr.RecordingStream | None = rec
        rec.log("world", rr.ViewCoordinates.RDF, static=True)
        self._flush()

    @classmethod
    def from_options(cls, path: str | Path, options: RecordingOptions, **kwargs: object) -> RerunSink:
        """A sink set up by the profile's `recording` section."""
        return cls(
            path,
            jpeg_quality=options.jpeg_quality,
            log_depth=options.depth,
            color_every=options.color_every,
            depth_every=options.depth_every,
            depth_format=options.depth_format,
            flush_every=options.flush_every,
            **kwargs,  # type: ignore[arg-type]
        )

    def prepare(self, frame: Frame) -> None:
        """Start encoding the images of `frame`, the next frame to be written after those already prepared,
        on a helper thread."""
        if self._rec is None:
            return
        n = self.frames_written + len(self._ahead)
        color = n % self.color_every == 0
        png = self.log_depth and n % self.depth_every == 0 and self.depth_format == "png"
        if (color or png) and self._encoder is None:
            self._encoder = ThreadPoolExecutor(1, thread_name_prefix="fieldsize-rrd-encode")
        encoder = self._encoder
        self._ahead.append((frame, n, encoder.submit(self._jpeg, frame.color) if color and encoder else None,
                            encoder.submit(self._png, frame.depth) if png and encoder else None))

    def write(self, result: FrameResult) -> None:
        rec = self._require_open()
        frame = result.frame
        n = self.frames_written
        ahead = self._ahead.popleft() if self._ahead else None
        if ahead is None or ahead[0] is not frame or ahead[1] != n:
            self._ahead.clear()  # out of step (a frame prepared and never written): encoded here from now on
            ahead = (frame, n, None, None)
        if not self._camera_logged:
            self._log_camera(rec, frame)
        rec.set_time("frame", sequence=frame.index)
        rec.set_time("time", duration=frame.timestamp_s)
        if n % self.color_every == 0:
            jpeg = ahead[2].result() if ahead[2] is not None else self._jpeg(frame.color)
            rec.log(COLOR, rr.EncodedImage(contents=jpeg, media_type="image/jpeg"))
        else:  # the media type alone: the viewer holds the last image, and the frame still has a colour row
            rec.log(COLOR, rr.EncodedImage.from_fields(media_type="image/jpeg"))
        if self.log_depth and n % self.depth_every == 0:
            rec.log(DEPTH, self._depth_image(frame, ahead[3].result() if ahead[3] is not None else None))
        self._log_measurements(rec, result)
        self.frames_written += 1
        if self.frames_written - self.frames_flushed >= self.flush_every:
            self._flush()

    def finish(self, end: SurveyEnd) -> None:
        """The final fruit table (periodic tables are left to fruits.csv), then the footer."""
        if end.fruits is not None:
            self.log_fruits(end.fruits.fruits)
        self.close()

    def log_target(
        self,
        points_mm: np.ndarray | None = None,
        residual_mm: np.ndarray | None = None,
        image_points_px: np.ndarray | None = None,
        roi_xyxy: tuple[float, float, float, float] | None = None,
    ) -> None:
        """A calibration target on the frame last written: its 3D points (coloured by their residual from
        the fit, blue 0 to red 3 sigma), points in the image (board corners), and the region of interest."""
        rec = self._require_open()
        if points_mm is not None and len(points_mm):
            colors = None
            if residual_mm is not None and len(residual_mm):
                r = np.abs(residual_mm)
                t = np.clip(r / max(3.0 * float(np.std(residual_mm)), 1e-6), 0.0, 1.0)
                colors = np.stack([255 * t, 64 * np.ones_like(t), 255 * (1 - t)], axis=1).astype(np.uint8)
            rec.log(TARGET_POINTS, rr.Points3D(np.asarray(points_mm) / 1000.0, colors=colors, radii=0.001))
        if image_points_px is not None and len(image_points_px):
            rec.log(TARGET_IMAGE_POINTS, rr.Points2D(np.asarray(image_points_px), radii=2.0, colors=[0, 255, 0]))
        if roi_xyxy is not None:
            rec.log(TARGET_ROI, rr.Boxes2D(array=[roi_xyxy], array_format=rr.Box2DFormat.XYXY, labels=["roi"]))
        self._flush()

    def log_static_text(self, entity_path: str, text: str, media_type: str = "text/plain") -> None:
        """A static text document, e.g. the run's manifest."""
        rec = self._require_open()
        rec.log(entity_path, rr.TextDocument(text, media_type=media_type), static=True)
        self._flush()

    def log_fruits(self, fruits: Sequence[Fruit]) -> None:
        """The fused fruit table (what fruits.csv holds, unrounded) as static AnyValues at `fruits`."""
        rec = self._require_open()
        rec.log(
            FUSED_FRUITS,
            rr.AnyValues(
                fruit_count=pa.array([len(fruits)], pa.int64()),  # present even when no fruit was found
                fruit_id=pa.array([f.fruit_id for f in fruits], pa.int64()),
                class_name=pa.array([f.class_name for f in fruits], pa.string()),
                sightings=pa.array([f.sightings for f in fruits], pa.int64()),
                sized=pa.array([f.sized for f in fruits], pa.bool_()),
                height_mm=pa.array([f.height_mm for f in fruits], pa.float64()),
                width_mm=pa.array([f.width_mm for f in fruits], pa.float64()),
                flags=pa.array(["|".join(f.flags) for f in fruits], pa.string()),
                row_x_mm=pa.array([f.row_center_mm[0] for f in fruits], pa.float64()),
                row_y_mm=pa.array([f.row_center_mm[1] for f in fruits], pa.float64()),
                row_z_mm=pa.array([f.row_center_mm[2] for f in fruits], pa.float64()),
                **_world_columns(fruits),
            ),
            static=True,
        )
        placed = [f for f in fruits if np.isfinite(f.row_center_mm).all()]
        rec.log(
            ROW_MAP,
            rr.Points3D(
                [np.asarray(f.row_center_mm) / 1000.0 for f in placed] or np.zeros((0, 3)),
                radii=[f.width_mm / 2000.0 if np.isfinite(f.width_mm) else FALLBACK_RADIUS_M for f in placed],
                labels=[box_label(f.class_name, f.height_mm, f.width_mm, f.fruit_id) for f in placed],
            ),
            static=True,
        )
        self._flush()

    def _require_open(self) -> rr.RecordingStream:
        if self._rec is None:
            raise SinkError(f"cannot write {self.path}: the recording is closed")
        return self._rec

    def _jpeg(self, rgb: np.ndarray) -> np.ndarray:
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            raise SinkError(f"cannot write {self.path}: JPEG encoding of a colour frame failed")
        return buf

    def _png(self, depth: np.ndarray) -> bytes:
        ok, buf = cv2.imencode(".png", np.ascontiguousarray(depth, dtype=np.uint16), PNG_PARAMS)
        if not ok:
            raise SinkError(f"cannot write {self.path}: PNG encoding of a depth frame failed")
        return buf.tobytes()

    def _depth_image(self, frame: Frame, png: bytes | None = None) -> rr.DepthImage | rr.EncodedDepthImage:
        """The frame's depth image; `png`, where given, is its PNG encoded ahead."""
        meter = 1.0 / frame.depth_scale
        if self.depth_format == "raw":
            return rr.DepthImage(frame.depth, meter=meter)
        blob = png if png is not None else self._png(frame.depth)
        return rr.EncodedDepthImage(blob=blob, media_type="image/png", meter=meter)

    def _log_camera(self, rec: rr.RecordingStream, frame: Frame) -> None:
        k = frame.intrinsics
        rec.log(
            CAMERA,
            rr.Pinhole(
                resolution=[k.width, k.height],
                focal_length=[k.fx, k.fy],
                principal_point=[k.cx, k.cy],
                camera_xyz=rr.ViewCoordinates.RDF,
            ),
            static=True,
        )
        rec.log(CALIBRATION, rr.TextDocument(calibration_json(frame), media_type="text/plain"), static=True)
        self._camera_logged = True

    def _log_measurements(self, rec: rr.RecordingStream, result: FrameResult) -> None:
        det, meas = result.detections, result.measurements
        names = [str(n) for n in det.class_name]
        track_ids = det.track_id if det.track_id is not None else np.full(len(names), -1, np.int64)
        labels = [
            box_label(n, h, w, int(t)) for n, h, w, t in zip(names, meas.height_mm, meas.width_mm, track_ids)
        ]
        # An empty frame logs empty batches, which clears the previous frame's boxes and points.
        world = {}
        if meas.world_mm is not None:
            world = {f"world_{axis}_mm": pa.array(meas.world_mm[:, k], pa.float64()) for k, axis in enumerate("xyz")}
        rec.log(
            DETECTIONS,
            rr.Boxes2D(array=det.xyxy, array_format=rr.Box2DFormat.XYXY, labels=labels, class_ids=det.class_id),
            rr.AnyValues(
                height_mm=pa.array(meas.height_mm, pa.float64()),
                width_mm=pa.array(meas.width_mm, pa.float64()),
                depth_mm=pa.array(result.samples.depth_mm, pa.float64()),
                confidence=pa.array(det.confidence, pa.float64()),
                flags=pa.array([_describe_flags(int(f)) for f in result.flags], pa.string()),
                track_id=pa.array(np.asarray(track_ids, np.int64), pa.int64()),
                **world,
            ),
        )
        located = np.isfinite(meas.center_mm).all(axis=1)
        radii_m = np.where(np.isfinite(meas.width_mm), meas.width_mm / 2000.0, FALLBACK_RADIUS_M)[located]
        rec.log(
            FRUIT,
            rr.Points3D(
                meas.center_mm[located] / 1000.0,
                radii=radii_m,
                labels=[label for label, ok in zip(labels, located) if ok],
                class_ids=det.class_id[located],
            ),
        )
        for entity, values in ((HEIGHT_SERIES, meas.height_mm), (WIDTH_SERIES, meas.width_mm)):
            finite = values[np.isfinite(values)]
            if finite.size:
                rec.log(entity, rr.Scalars(float(finite.mean())))
        rec.log(COUNT_SERIES, rr.Scalars(float(len(result))))

    def _flush(self) -> None:
        """Return once everything logged is in the file; on failure close and raise SinkError."""
        rec = self._require_open()
        try:
            if self._relay is None:
                rec.flush(timeout_sec=self.flush_timeout_s)
                self.frames_flushed = self.frames_written
                return
            self._relay.run(lambda: rec.flush(timeout_sec=self.flush_timeout_s))
            error: BaseException | None = self._relay.error
        except RuntimeError as exc:
            error = exc
        if error is None:
            self.frames_flushed = self.frames_written
        else:
            self._rec = None
            self._finish(rec)
            kept = f" (it keeps the first {self.frames_flushed} frames)" if self.frames_written else ""
            raise SinkError(f"cannot write {self.path}: {_one_line(error)}{kept}")

    def _finish(self, rec: rr.RecordingStream) -> None:
        """Disconnect (Rerun writes its footer, which allows random access) and close the file."""
        self._ahead.clear()
        if self._encoder is not None:
            self._encoder.shutdown(wait=True, cancel_futures=True)  # the images of frames prepared ahead
            self._encoder = None
        if self._relay is None:
            rec.disconnect()
            return
        try:
            self._relay.run(rec.disconnect)
        finally:
            self._relay.close()

    def close(self) -> None:
        if self._rec is None:
            return
        self._flush()
        rec, self._rec = self._rec, None
        try:
            self._finish(rec)
        except RuntimeError as exc:
            raise SinkError(f"cannot write {self.path}: {_one_line(exc)}") from None
        if self._relay is not None and self._relay.error is not None:
            raise SinkError(f"cannot write {self.path}: {_one_line(self._relay.error)}")

    def __enter__(self) -> RerunSink:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
