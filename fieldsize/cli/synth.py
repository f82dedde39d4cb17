"""`fieldsize synth`: render a synthetic scene to a RealSense recording with ground truth."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from fieldsize.cli.edge import console, err_console, handle_errors
from fieldsize.errors import ConfigError, SinkError


def _size(text: str | None) -> tuple[int | None, int | None]:
    if text is None:
        return None, None
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise ConfigError(f"--size: expected WIDTHxHEIGHT (e.g. 1280x720), got '{text}'")
    return int(parts[0]), int(parts[1])


def _triple_mm(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3:
        raise ConfigError(f"--registration-error-mm: expected X,Y,Z in mm (e.g. 3,0,0), got '{text}'")
    return values[0], values[1], values[2]


@handle_errors
def synth_command(
    scenario: Annotated[str, typer.Argument(metavar="SCENARIO", help="lab, field, row, wall, board, ground or random.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="The .db3 recording to write (truth CSV and scene JSON beside it).")],
    frames: Annotated[int | None, typer.Option("--frames", "-n", min=1, help="Number of frames (default: the scenario's).")] = None,
    seed: Annotated[int, typer.Option("--seed", help="Random seed; the same seed gives the same recording.")] = 0,
    size: Annotated[str | None, typer.Option(
        "--size", help="WIDTHxHEIGHT of both streams (default 640x480; `random` draws one per seed).")] = None,
    focal_error_pct: Annotated[
        float, typer.Option(help="Fault: the colour fx, fy WRITTEN to the recording are this % off.")] = 0.0,
    depth_scale_error_pct: Annotated[
        float, typer.Option(help="Fault: every reported depth is this % too long.")] = 0.0,
    registration_error_mm: Annotated[
        str, typer.Option(help="Fault: X,Y,Z mm added to the WRITTEN depth-to-colour translation.")] = "0,0,0",
    height_mm: Annotated[
        float | None, typer.Option(help="Mount (wall, ground): camera height above the ground, mm [800].")] = None,
    pitch_deg: Annotated[float | None, typer.Option(help="Mount: pitch, < 0 looks down [-15].")] = None,
    roll_deg: Annotated[
        float | None, typer.Option(help="Mount: roll about the optical axis, > 0 lowers the right side [0].")] = None,
    distance_mm: Annotated[float | None, typer.Option(
        "--distance-mm", help="wall: only this distance (mm, 200-4000), facing the camera unless --tilt-deg "
                              "[all seven, 400-2000].")] = None,
    tilt_deg: Annotated[float | None, typer.Option(
        "--tilt-deg", help="wall: only this tilt about the vertical (deg, within +-80) [0, 15 and 30].")] = None,
) -> None:
    """Render a synthetic scene through a D435-like depth model into a real .db3 recording.

    `synth wall --distance-mm 1000` makes a one-distance recording for `calibrate depth-quality`.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from fieldsize.synth import CameraFaults, MountPose, generate

    faults = CameraFaults(1.0 + focal_error_pct / 100.0, 1.0 + depth_scale_error_pct / 100.0,
                          _triple_mm(registration_error_mm))
    width, height = _size(size)
    if scenario != "wall" and (distance_mm, tilt_deg) != (None, None):
        raise ConfigError(f"--distance-mm, --tilt-deg: only the 'wall' scenario takes them, not '{scenario}'")
    mount = None
    if (height_mm, pitch_deg, roll_deg) != (None, None, None):
        default = MountPose()
        mount = MountPose(default.height_mm if height_mm is None else height_mm,
                          default.pitch_deg if pitch_deg is None else pitch_deg,
                          default.roll_deg if roll_deg is None else roll_deg)
    with Progress(
        TextColumn(f"[bold]synth {scenario}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        console=err_console, transient=True,
    ) as bar:
        task = bar.add_task("synth", total=frames)
        try:
            result = generate(scenario, out, frames=frames, seed=seed, width=width, height=height, faults=faults,
                              mount=mount, distances_mm=None if distance_mm is None else (distance_mm,),
                              tilts_deg=None if tilt_deg is None else (tilt_deg,),
                              progress=lambda done, total: bar.update(task, completed=done, total=total))
        except OSError as exc:  # a read-only or full folder, an output path that is a folder, ...
            raise SinkError(f"cannot write {exc.filename or out}: {exc.strerror or exc}") from None
    console.print(f"wrote {result.frames} frames, {result.fruit} fruit: {result.recording}")
    console.print(f"ground truth: {result.truth}")
    console.print(f"scene: {result.scene}")
