"""Few malloc arenas for a long survey, so that its resident memory stays flat.

glibc gives each thread that allocates an arena of its own (up to eight per core). A survey's threads (the
measuring workers, the read-ahead, the recording's encoder, Rerun's writer, OpenCV's) free image-sized
buffers in one arena and allocate the next frame's in another, and each arena keeps its freed memory
scattered between live blocks where `malloc_trim` cannot hand it back: a 3000-frame survey grew by about
24 MiB after its first 300 frames with the default arenas, and by under 2 MiB with two
(docs/benchmarks/memory.md). Two arenas cost little speed, as the heavy work (OpenCV, numpy, Rerun's
encoding) allocates once per frame, not per pixel.

glibc fixes its arena limit when a second thread first allocates, so the cap is set first thing in
`fieldsize`'s entry point, before any import (numpy's BLAS, OpenCV, onnxruntime) starts a thread; called
later (a survey run from Python after those imports) it changes nothing. A no-op away from glibc, and
where the user set MALLOC_ARENA_MAX: that is their choice.
"""

from __future__ import annotations

import ctypes
import os
import sys

M_ARENA_MAX = -8  # glibc's mallopt parameter (malloc.h)
SURVEY_ARENAS = 2


def limit_malloc_arenas(count: int = SURVEY_ARENAS) -> bool:
    """Cap glibc's malloc arenas at `count` for the threads that allocate from now on; True if capped."""
    if not sys.platform.startswith("linux") or os.environ.get("MALLOC_ARENA_MAX"):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    return bool(mallopt(M_ARENA_MAX, count))
