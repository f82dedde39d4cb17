"""OpenCV on one thread while frames are measured side by side.

OpenCV splits each call (a colour conversion, a morphology pass) over a pool of its own threads, one per
core. With two measuring workers already on two cores those threads only queue behind each other: the
colour detector took 40 ms of CPU per 640x480 frame with OpenCV's pool against 25 ms without it, in the
same wall time. So while a survey measures frames in parallel, OpenCV runs each call on its caller's thread,
and gets its pool back afterwards.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator


@contextlib.contextmanager
def opencv_on_callers_thread(when: bool) -> Iterator[None]:
    """OpenCV single-threaded within the block, when `when`; as it was afterwards."""
    if not when:
        yield
        return
    import cv2

    before = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setNumThreads(before)
