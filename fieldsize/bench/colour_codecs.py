"""Colour frames as JPEG stills or as an H.264 stream: bytes and encoding time per frame, on the same frames.

The recording keeps colour as JPEG (Rerun's EncodedImage). H.264 (Rerun's VideoStream) is measured here
with PyAV's libx264 where PyAV is installed; it is not a dependency of fieldsize. Only encoding is timed:
what goes to the file is the encoded bytes either way.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

H264_PRESET = "ultrafast"
H264_CRF = 23
H264_KEYFRAME_EVERY = 30  # frames: a viewer seeking in the recording decodes at most this many


@dataclass(frozen=True)
class CodecCost:
    name: str
    frames: int  # frames encoded
    of_frames: int  # frames of the recording they stand for
    size_bytes: int
    encode_ms_per_frame: float  # per encoded frame

    @property
    def bytes_per_recorded_frame(self) -> float:
        return self.size_bytes / max(self.of_frames, 1)


def jpeg_cost(colours: Sequence[np.ndarray], quality: int, every: int = 1) -> CodecCost:
    import cv2

    chosen = list(colours[::every])
    start, size = time.perf_counter(), 0
    for rgb in chosen:
        ok, data = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
        size += len(data) if ok else 0
    ms = 1000.0 * (time.perf_counter() - start) / max(len(chosen), 1)
    label = "every frame" if every == 1 else f"every {every}nd frame" if every == 2 else f"every {every}th frame"
    return CodecCost(f"JPEG quality {quality}, {label}", len(chosen), len(colours), size, ms)


def h264_available() -> bool:
    try:
        import av
    except ImportError:
        return False
    return "libx264" in av.codecs_available


def h264_cost(colours: Sequence[np.ndarray], fps: float, every: int = 1) -> CodecCost:
    """libx264 at H264_PRESET / H264_CRF, a keyframe every H264_KEYFRAME_EVERY frames, no B-frames (Rerun's
    VideoStream has no decoding timestamps)."""
    import av

    chosen = list(colours[::every])
    h, w = chosen[0].shape[:2]
    codec = av.CodecContext.create("libx264", "w")
    codec.width, codec.height, codec.pix_fmt = w - w % 2, h - h % 2, "yuv420p"
    codec.framerate = round(fps / every)
    codec.options = {"preset": H264_PRESET, "crf": str(H264_CRF), "bf": "0", "g": str(H264_KEYFRAME_EVERY)}
    start, size = time.perf_counter(), 0
    for rgb in chosen:
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb[: codec.height, : codec.width]), format="rgb24")
        size += sum(packet.size for packet in codec.encode(frame))
    size += sum(packet.size for packet in codec.encode(None))
    ms = 1000.0 * (time.perf_counter() - start) / max(len(chosen), 1)
    label = "every frame" if every == 1 else f"every {every}nd frame" if every == 2 else f"every {every}th frame"
    return CodecCost(f"H.264 (libx264 {H264_PRESET}, CRF {H264_CRF}), {label}", len(chosen), len(colours), size, ms)


def compare(colours: Sequence[np.ndarray], quality: int, fps: float, every: int) -> tuple[list[CodecCost], str | None]:
    """(the costs, a note when H.264 could not be measured)."""
    costs = [jpeg_cost(colours, quality), jpeg_cost(colours, quality, every)]
    if not h264_available():
        return costs, "H.264 not measured: PyAV (pip install av) with libx264 is not installed"
    costs += [h264_cost(colours, fps), h264_cost(colours, fps, every)]
    return costs, None


def markdown_rows(costs: Sequence[CodecCost], fps: float) -> list[str]:
    lines = [
        "| colour as | frames encoded | MB per minute | encode ms per encoded frame | size vs JPEG every frame |",
        "|---|---:|---:|---:|---:|",
    ]
    base = costs[0].bytes_per_recorded_frame if costs else 1.0
    for c in costs:
        per_minute = c.bytes_per_recorded_frame * fps * 60.0 / 1e6
        lines.append(f"| {c.name} | {c.frames} of {c.of_frames} | {per_minute:.1f} | {c.encode_ms_per_frame:.1f} | "
                     f"{c.bytes_per_recorded_frame / base:.2f} |")
    return lines
