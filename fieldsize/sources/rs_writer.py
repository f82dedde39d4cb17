"""Write real RealSense recordings (.db3) from arrays, through pyrealsense2's software device and recorder.

The file holds a depth stream and a colour stream with their own intrinsics, the depth units and the
depth-to-colour extrinsic, exactly as a D4xx recording does, so playback exercises `rs.align`.

The SDK's recorder stores frames on a thread of its own behind a bounded queue, and drops the oldest
without a word when frames come faster than it stores them (300 640x480 frames written back to back:
254 in the file). So frames are handed to it at most one per `pace_s`, and the file is counted once
closed: a recording that holds fewer colour frames than were written is an error, never a short file
that passes for the scene.
"""

from __future__ import annotations

import time
from pathlib import Path
from types import TracebackType

import numpy as np

from fieldsize.errors import SourceError
from fieldsize.types import CameraIntrinsics, Extrinsics


def _rs():
    try:
        import pyrealsense2 as rs
    except ImportError as exc:  # missing libusb is the usual cause
        raise SourceError(f"pyrealsense2 is not usable: {exc}") from None
    return rs


def _rs_intrinsics(rs, intr: CameraIntrinsics):
    i = rs.intrinsics()
    i.width, i.height = intr.width, intr.height
    i.fx, i.fy, i.ppx, i.ppy = intr.fx, intr.fy, intr.cx, intr.cy
    i.model = rs.distortion.brown_conrady
    i.coeffs = list(intr.coeffs)
    return i


class RealSenseWriter:
    """Context manager: `with RealSenseWriter(path, color_intr, depth_intr, ext) as w: w.write(color, depth, t)`."""

    def __init__(
        self,
        path: str | Path,
        color_intrinsics: CameraIntrinsics,
        depth_intrinsics: CameraIntrinsics,
        depth_to_color: Extrinsics,
        depth_scale: float = 0.001,
        fps: int = 30,
        device_name: str = "fieldsize synthetic D435",
        serial: str = "000000000000",
        pace_s: float = 0.02,
    ) -> None:
        self.path = Path(path)
        if self.path.suffix != ".db3":
            raise SourceError(f"pyrealsense2 records only .db3 files, not '{self.path.suffix}': {self.path}")
        self.color_intrinsics = color_intrinsics
        self.depth_intrinsics = depth_intrinsics
        self.depth_to_color = depth_to_color
        self.depth_scale = depth_scale
        self.fps = fps
        self.device_name = device_name
        self.serial = serial
        self.count = 0
        self.pace_s = pace_s  # the least time between two frames handed to the recorder
        self._last_write = -float("inf")
        self._keep: list[np.ndarray] = []  # the SDK reads pixel buffers asynchronously

    def __enter__(self) -> RealSenseWriter:
        rs = _rs()
        self._rs = rs
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists():
            self.path.unlink()
        dev = rs.software_device()
        depth_sensor = dev.add_sensor("Stereo Module")
        color_sensor = dev.add_sensor("RGB Camera")

        def stream(kind, uid, intr, bpp, fmt):
            vs = rs.video_stream()
            vs.type, vs.index, vs.uid = kind, 0, uid
            vs.width, vs.height, vs.fps, vs.bpp, vs.fmt = intr.width, intr.height, self.fps, bpp, fmt
            vs.intrinsics = _rs_intrinsics(rs, intr)
            return vs

        self._depth_profile = depth_sensor.add_video_stream(
            stream(rs.stream.depth, 0, self.depth_intrinsics, 2, rs.format.z16)
        ).as_video_stream_profile()
        self._color_profile = color_sensor.add_video_stream(
            stream(rs.stream.color, 1, self.color_intrinsics, 3, rs.format.rgb8)
        ).as_video_stream_profile()
        depth_sensor.add_read_only_option(rs.option.depth_units, float(self.depth_scale))
        ext = rs.extrinsics()
        ext.rotation = self.depth_to_color.rotation.T.reshape(-1).tolist()  # librealsense stores column-major
        ext.translation = self.depth_to_color.translation.tolist()
        self._depth_profile.register_extrinsics_to(self._color_profile, ext)
        dev.register_info(rs.camera_info.name, self.device_name)
        dev.register_info(rs.camera_info.serial_number, self.serial)
        self._recorder = rs.recorder(str(self.path), dev)
        depth_sensor.open(self._depth_profile)
        color_sensor.open(self._color_profile)
        self._syncer = rs.syncer()
        depth_sensor.start(self._syncer)
        color_sensor.start(self._syncer)
        self._dev, self._depth_sensor, self._color_sensor = dev, depth_sensor, color_sensor
        return self

    def write(self, color_rgb: np.ndarray, depth: np.ndarray, timestamp_s: float | None = None) -> None:
        rs = self._rs
        ci, di = self.color_intrinsics, self.depth_intrinsics
        if color_rgb.shape != (ci.height, ci.width, 3) or color_rgb.dtype != np.uint8:
            raise ValueError(f"colour must be uint8 ({ci.height}, {ci.width}, 3), got {color_rgb.dtype} {color_rgb.shape}")
        if depth.shape != (di.height, di.width) or depth.dtype != np.uint16:
            raise ValueError(f"depth must be uint16 ({di.height}, {di.width}), got {depth.dtype} {depth.shape}")
        wait = self._last_write + self.pace_s - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        self._last_write = time.perf_counter()
        t_ms = (self.count / self.fps if timestamp_s is None else timestamp_s) * 1000.0
        depth = np.ascontiguousarray(depth)
        color = np.ascontiguousarray(color_rgb)
        self._keep[:] = [depth, color]
        f = rs.software_video_frame()
        f.pixels, f.bpp, f.stride = depth, 2, di.width * 2
        f.timestamp, f.domain, f.frame_number = t_ms, rs.timestamp_domain.hardware_clock, self.count
        f.profile = self._depth_profile
        f.depth_units = float(self.depth_scale)
        self._depth_sensor.on_video_frame(f)
        g = rs.software_video_frame()
        g.pixels, g.bpp, g.stride = color, 3, ci.width * 3
        g.timestamp, g.domain, g.frame_number = t_ms, rs.timestamp_domain.hardware_clock, self.count
        g.profile = self._color_profile
        self._color_sensor.on_video_frame(g)
        self.count += 1

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        for sensor in (self._depth_sensor, self._color_sensor):
            sensor.stop()
            sensor.close()
        # The recorder flushes and closes the file when the last reference goes.
        del self._recorder
        self._syncer = None
        self._keep.clear()
        if exc_type is None and self.count:
            from fieldsize.sources.realsense import recorded_color_frames

            kept = recorded_color_frames(self.path)
            if kept is not None and kept < self.count:
                raise SourceError(
                    f"{self.path}: the SDK's recorder kept {kept} of the {self.count} frames written (it drops "
                    f"frames handed to it faster than it stores them); write them more slowly (pace_s, now "
                    f"{self.pace_s} s)"
                )
