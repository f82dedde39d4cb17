"""How many surveys run at once on this machine by default: one per core, fewer when memory is short."""

from __future__ import annotations

import os

MEMORY_PER_JOB_BYTES = int(1.5 * 2**30)  # a survey's peak (decoded frames, the fruit stage, Rerun's buffer)


def cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def available_memory_bytes() -> int | None:
    """MemAvailable from /proc/meminfo (Linux), else the free physical pages; None when unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def default_jobs(runs: int | None = None) -> int:
    """Cores, capped by available memory / MEMORY_PER_JOB_BYTES and by the number of runs; at least 1."""
    jobs = cores()
    memory = available_memory_bytes()
    if memory is not None:
        jobs = min(jobs, memory // MEMORY_PER_JOB_BYTES)
    if runs is not None:
        jobs = min(jobs, runs)
    return max(1, int(jobs))
