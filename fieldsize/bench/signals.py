"""Signals benchmark (issue 12): SIGINT, SIGTERM and SIGHUP sent to a survey at seeded random moments; does
every one leave outputs that `fieldsize review --summary` accepts?

Each survey is a child process started as a script or a supervisor would start it: SIGINT, SIGTERM and
SIGHUP at their default disposition (not under nohup, which would leave SIGHUP ignored), a session of its
own (so that a Ctrl-C on the benchmark reaches only the benchmark, which then stops its child). A first,
unsignalled survey of the input gives its frame count; each trial draws a frame from it (seeded) and sends
its signal (SIGINT, SIGTERM and SIGHUP in turn, from a seeded shuffle) as soon as detections.csv holds a
row of that frame: a moment in the survey's progress, whatever the machine's load. Each trial reports the
seconds since its survey started, the exit code, the frames committed (manifest.json), the manifest's
status and the exit code of `review --summary` on the run folder.
"""

from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from fieldsize.bench.report_header import report_header

SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")
CLI = "from fieldsize.cli.app import main; main()"
POLL_S = 0.02


@dataclass(frozen=True)
class Trial:
    number: int
    signal: str
    at_frame: int  # the signal went once detections.csv held a row of this frame
    moment_s: float  # seconds after the survey started
    exit_code: int
    frames: int | None  # committed: manifest.json's count (None: no manifest)
    status: str  # manifest.json's status
    review_code: int
    review_line: str  # the last line `review --summary` printed
    delivered: bool  # False: the survey had ended before the frame came

    @property
    def ok(self) -> bool:
        return self.review_code == 0


@dataclass(frozen=True)
class Reference:
    first_frame_s: float  # when the unsignalled survey had committed its first frame
    end_s: float
    frames: int


def _default_signals() -> None:
    for name in SIGNALS:
        signal.signal(getattr(signal, name), signal.SIG_DFL)


def _start(input_spec: str, profile: str, out: Path, frames: int | None) -> subprocess.Popen:
    argv = [sys.executable, "-c", CLI, "survey", input_spec, "-p", profile, "--out", str(out), "-q"]
    if frames is not None:
        argv += ["--max-frames", str(frames)]
    return subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, preexec_fn=_default_signals,
                            start_new_session=True)


def _manifest(out: Path) -> dict:
    try:
        data = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def last_frame(out: Path) -> int:
    """The frame of detections.csv's last complete row (-1: none yet)."""
    try:
        with open(out / "detections.csv", "rb") as f:
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - 4096))
            tail = f.read()
    except OSError:
        return -1
    lines = tail.split(b"\n")[:-1]  # what follows the last newline is a row being written
    for line in reversed(lines):
        head = line.split(b",", 1)[0]
        if head.isdigit():
            return int(head)
    return -1


def _wait(proc: subprocess.Popen, what: str) -> str:
    try:
        _, err = proc.communicate(timeout=3600)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    return (err or b"").decode("utf-8", "replace")


def reference(input_spec: str, profile: str, frames: int | None, folder: Path) -> Reference:
    """An unsignalled survey: when its first frame was committed, when it ended, and its frame count."""
    from fieldsize.errors import FieldsizeError

    out = folder / "reference"
    start = time.monotonic()
    proc = _start(input_spec, profile, out, frames)
    first: float | None = None
    try:
        while proc.poll() is None:
            if first is None and last_frame(out) >= 0:
                first = time.monotonic() - start
            time.sleep(POLL_S)
        end = time.monotonic() - start
    finally:
        if proc.poll() is None:
            proc.kill()
    err = _wait(proc, "reference")
    if proc.returncode != 0:
        tail = (err.strip().splitlines() or ["no output"])[-1]
        raise FieldsizeError(f"the unsignalled survey of {input_spec} failed (exit {proc.returncode}): {tail}")
    return Reference(first if first is not None else 0.0, end, int(_manifest(out).get("frames") or 0))


def review_summary(out: Path) -> tuple[int, str]:
    proc = subprocess.run([sys.executable, "-c", CLI, "review", str(out), "--summary"], capture_output=True,
                          text=True, timeout=900)
    lines = [line.strip() for line in (proc.stdout + proc.stderr).splitlines() if line.strip()]
    return proc.returncode, lines[-1] if lines else ""


def trial(number: int, name: str, at_frame: int, input_spec: str, profile: str, frames: int | None,
          folder: Path) -> Trial:
    out = folder / f"trial-{number:02d}"
    start = time.monotonic()
    proc = _start(input_spec, profile, out, frames)
    delivered = False
    try:
        while proc.poll() is None and last_frame(out) < at_frame:
            time.sleep(POLL_S)
        moment = time.monotonic() - start
        if proc.poll() is None:
            proc.send_signal(getattr(signal, name))
            delivered = True
        _wait(proc, name)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    manifest = _manifest(out)
    code, line = review_summary(out)
    frames_done = manifest.get("frames")
    return Trial(number, name, at_frame, moment, proc.returncode,
                 frames_done if isinstance(frames_done, int) else None, str(manifest.get("status", "no manifest")),
                 code, line, delivered)


def plan(trials: int, seed: int, ref: Reference) -> list[tuple[str, int]]:
    """(signal, frame) per trial: each signal in turn from a seeded shuffle, frames drawn uniformly from
    those of the unsignalled survey but its last (whose row may be the survey's end)."""
    rng = random.Random(seed)
    order = list(SIGNALS)
    rng.shuffle(order)
    return [(order[i % len(order)], rng.randrange(0, max(1, ref.frames - 1))) for i in range(trials)]


def run_signals(
    input_spec: str, profile: str, trials: int, seed: int, frames: int | None = None,
    progress: Callable[[str], None] | None = None, keep: Path | None = None,
) -> tuple[Reference, list[Trial]]:
    """The reference survey, then `trials` signalled ones, each in a fresh process; run folders go to a
    temporary folder (or `keep`)."""
    say = progress or (lambda text: None)
    with tempfile.TemporaryDirectory(prefix="fieldsize-bench-signals-") as tmp:
        folder = keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        say("surveying once without a signal (the frames to draw the moments from) ...")
        ref = reference(input_spec, profile, frames, folder)
        results = []
        for number, (name, at_frame) in enumerate(plan(trials, seed, ref), start=1):
            say(f"trial {number}/{trials}: {name} once frame {at_frame} is written ...")
            results.append(trial(number, name, at_frame, input_spec, profile, frames, folder))
    return ref, results


def markdown(ref: Reference, trials: Sequence[Trial], input_spec: str, profile: str, seed: int, command: str) -> str:
    ok = sum(t.ok for t in trials)
    delivered = [t for t in trials if t.delivered]
    lines = [
        *report_header("Signals at random moments of a survey", command),
        f"Input {input_spec}, profile `{profile}`, seed {seed}. Each survey is a child process with SIGINT, SIGTERM and "
        "SIGHUP at their default disposition (not under nohup) in a session of its own. An unsignalled survey "
        f"wrote its first detection {ref.first_frame_s:.1f} s after it started and ended after {ref.end_s:.1f} s "
        f"({ref.frames} frames). Each trial draws a frame from those (seeded) and sends its signal as soon as "
        "detections.csv holds a row of that frame (or a later one), so that the moment is one of the survey's "
        "progress whatever the machine's load; the seconds since its survey started are given too. Expected: "
        "exit 128 + the signal (130, 143, 129), status `interrupted (SIG...)`, and `review --summary` exit 0 "
        "(every output readable and in agreement).",
        "",
        "| trial | signal | at frame | moment (s) | exit code | frames committed | manifest status | review --summary exit "
        "| review says |",
        "|---:|---|---:|---:|---:|---:|---|---:|---|",
    ]
    for t in trials:
        frames = "-" if t.frames is None else str(t.frames)
        moment = f"{t.moment_s:.1f}" + ("" if t.delivered else " (ended before)")
        lines.append(f"| {t.number} | {t.signal} | {t.at_frame} | {moment} | {t.exit_code} | {frames} | {t.status} | "
                     f"{t.review_code} | {t.review_line.replace('|', '/')} |")
    lines += [
        "",
        f"**{ok} of {len(trials)}** trials left outputs on which `review --summary` exits 0 "
        f"({len(delivered)} signals delivered while the survey ran"
        + (f"; {len(trials) - len(delivered)} came after it had ended" if len(delivered) < len(trials) else "")
        + ").",
    ]
    return "\n".join(lines) + "\n"
