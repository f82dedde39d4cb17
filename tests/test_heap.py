"""fieldsize.heap: a survey's threads share two malloc arenas (glibc), so that freed frames are reused."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc arenas")

COUNT_ARENAS = """
    import ctypes, os, tempfile, threading
    from fieldsize.heap import limit_malloc_arenas
    capped = {cap} and limit_malloc_arenas()
    together = threading.Barrier(6)
    def allocate():
        keep = [bytearray(20_000) for _ in range(50)]  # above pymalloc's sizes: glibc's malloc
        together.wait()  # all six alive at once: a finished thread's arena would be handed on
    threads = [threading.Thread(target=allocate) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    libc = ctypes.CDLL(None)
    libc.fopen.restype = ctypes.c_void_p
    libc.fopen.argtypes = (ctypes.c_char_p, ctypes.c_char_p)
    libc.malloc_info.argtypes = (ctypes.c_int, ctypes.c_void_p)
    libc.fclose.argtypes = (ctypes.c_void_p,)
    path = tempfile.mktemp()
    f = libc.fopen(path.encode(), b"w")
    libc.malloc_info(0, f)
    libc.fclose(f)
    print(capped, open(path).read().count("<heap nr="))
    os.remove(path)
"""


def arenas(cap: bool, env: dict | None = None) -> tuple[bool, int]:
    import os

    code = textwrap.dedent(COUNT_ARENAS.format(cap=cap))
    environ = {k: v for k, v in os.environ.items() if k != "MALLOC_ARENA_MAX"} | (env or {})
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=environ, check=True)
    capped, count = out.stdout.split()
    return capped == "True", int(count)


def test_threads_share_two_arenas_once_capped():
    uncapped = arenas(False)
    if uncapped[1] <= 2:
        pytest.skip(f"this libc gave {uncapped[1]} arenas to six threads without a cap (not glibc?)")
    assert arenas(True) == (True, 2)


def test_the_users_own_setting_is_left_alone():
    assert arenas(True, {"MALLOC_ARENA_MAX": "4"})[0] is False
