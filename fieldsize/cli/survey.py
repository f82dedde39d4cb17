"""`fieldsize survey`: measure every fruit in a recording, a folder of frames or a live camera."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from rich.markup import escape

from fieldsize.cli.edge import console, err_console, fail, handle_errors
from fieldsize.errors import ConfigError
from fieldsize.profile_files import DEFAULT_PROFILE

if TYPE_CHECKING:
    from rich.table import Table

    from fieldsize.batch.batch_file import RunEntry
    from fieldsize.pipeline import SurveyStats
    from fieldsize.survey import SurveyOutputs
    from fieldsize.types import FrameResult


def default_out_dir() -> Path:
    return Path("fieldsize-runs") / time.strftime("survey-%Y%m%d-%H%M%S")


def _sample_input() -> str:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from fieldsize.sample import ensure_sample, sample_path

    if not sample_path().is_file():
        err_console.print("no input given: generating the built-in sample row recording (once) ...")
        with Progress(TextColumn("sample"), BarColumn(), MofNCompleteColumn(), console=err_console) as bar:
            task = bar.add_task("sample", total=None)
            path = ensure_sample(lambda done, total: bar.update(task, completed=done, total=total))
    else:
        path = ensure_sample()
    err_console.print(f"surveying the built-in sample {path}")
    return str(path)


def summary_table(stats: SurveyStats, outputs: SurveyOutputs) -> Table:
    import numpy as np
    from rich.table import Table

    table = Table(title="survey summary", show_header=True, header_style="bold")
    table.add_column("what")
    table.add_column("value", justify="right")
    table.add_row("frames", str(stats.frames))
    table.add_row("detections", str(stats.detections))
    table.add_row("sized", str(stats.sized))
    if stats.not_fruit:
        table.add_row("not fruit (depth check), not sized", str(stats.not_fruit))
    if stats.references:
        table.add_row("reference objects (not fruit), not counted", str(stats.references))
    if stats.fruits is not None:
        table.add_row("fruit counted / sized", f"{stats.fruits} / {stats.fruits_sized}")
    if stats.tracks_not_fruit:
        table.add_row("tracks left out: not fruit", str(stats.tracks_not_fruit))
    if stats.tracks_unverified:
        table.add_row("tracks left out: never checked nor measured", str(stats.tracks_unverified))
    if stats.registration is not None:
        from fieldsize.registration_check import describe

        table.add_row("depth-to-colour registration", describe(stats.registration))
    for label, values in (("height mm", stats.heights_mm), ("width mm", stats.widths_mm)):
        if values:
            a = np.asarray(values)
            sd = a.std(ddof=1) if a.size > 1 else 0.0
            table.add_row(f"{label} mean / SD", f"{a.mean():.1f} / {sd:.1f}")
        else:
            table.add_row(f"{label} mean / SD", "-")
    if stats.masses_g:
        a = np.asarray(stats.masses_g)
        table.add_row("mass g mean / SD", f"{a.mean():.0f} / {a.std(ddof=1) if a.size > 1 else 0.0:.0f}")
    for name, count in sorted(stats.classes.items()):
        table.add_row(f"class {name}", str(count))
    for name, count in sorted(stats.flags.items()):
        table.add_row(f"flag {name}", str(count))
    table.add_row("frames / s", f"{stats.fps:.1f}")
    for stage, ms in stats.ms_per_frame().items():
        table.add_row(f"ms per frame: {stage}", f"{ms:.2f}")
    table.add_row("detections.csv", str(outputs.detections_csv))
    if outputs.fruits_csv is not None:
        table.add_row("fruits.csv", str(outputs.fruits_csv))
    if outputs.recording is not None:
        table.add_row("recording", str(outputs.recording))
    table.add_row("manifest", str(outputs.manifest))
    return table


@handle_errors
def survey_command(
    inputs: Annotated[
        list[str] | None,
        typer.Argument(
            metavar="INPUT",
            help="A .db3/.bag recording, a folder of frames, an image file (camera.yaml beside it), or 'live'. "
            "Several inputs, a folder of recordings, a glob ('rows/*.db3') or a list file (@rows.txt, or a .txt "
            "file) make a batch: one run folder per input under --out. Default: the built-in sample.",
        ),
    ] = None,
    profile: Annotated[str, typer.Option("--profile", "-p", help="Profile name or YAML path.")] = DEFAULT_PROFILE,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Output folder (default fieldsize-runs/survey-<time>, "
                                             "or batch-<time> for a batch).")] = None,
    max_frames: Annotated[int | None, typer.Option("--max-frames", min=1, help="Stop after this many frames.")] = None,
    no_rerun: Annotated[bool, typer.Option("--no-rerun", help="Do not write recording.rrd.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar or progress lines.")] = False,
    overrides: Annotated[list[str] | None, typer.Option(
        "--set", metavar="PATH=VALUE",
        help="Override one profile setting, e.g. detector.options.conf=0.3 (VALUE read as YAML; repeatable). "
        "Checked as the profile is; recorded in manifest.json.",
    )] = None,
    overwrite: Annotated[bool, typer.Option(
        "--overwrite", help="Replace the run already in --out: its files are kept aside until this run's first "
        "frame, then removed; put back if this run ends before one. One input only.",
    )] = False,
    workers: Annotated[int | None, typer.Option(
        "--workers", "-w", min=1, help="Frames measured at once, each on a thread with plugins of its own "
        "(default: 2 with two cores or more; 1 measures each frame before reading the next). Results are the same.",
    )] = None,
    jobs: Annotated[int | None, typer.Option(
        "--jobs", "-j", min=1, help="Batch: surveys at once, each in its own process "
        "(default: the cores, fewer when memory is short: about 1.5 GB each).",
    )] = None,
    redo: Annotated[bool, typer.Option(
        "--redo", help="Batch: survey again the runs already complete (default: skip those made from the same "
        "input, profile and version; unfinished runs are always surveyed again).",
    )] = False,
    cluster: Annotated[str | None, typer.Option(
        "--cluster", metavar="ADDRESS", help="Batch: submit the surveys to this Dask scheduler (tcp://host:8786; "
        "default $FIELDSIZE_DASK_SCHEDULER unless --jobs is given, else run here). Inputs and --out must be at the "
        "same paths on every worker. Needs Dask: pip install 'fieldsize\\[cluster]'.",
    )] = None,
) -> None:
    """Detect, locate and size every fruit, writing detections.csv, recording.rrd and manifest.json.

    A bar shows the progress on a terminal; otherwise (a log, a pipe) a plain line every 50 frames or 10%.
    With several inputs, each is surveyed into its own folder under --out, listed in --out/batch.json."""
    from fieldsize.batch.cluster import scheduler_address
    from fieldsize.batch.inputs import is_batch

    specs = list(inputs or [])
    if cluster and jobs is not None:
        raise ConfigError("--jobs is for surveys on this machine: with --cluster the Dask workers run them")
    address = scheduler_address(cluster) if jobs is None else None  # --jobs runs here, whatever the variable says
    if is_batch(specs) or (specs and cluster):
        if overwrite:
            raise ConfigError("--overwrite is for one input: in a batch unfinished runs are surveyed again anyway, "
                              "and --redo replaces complete ones")
        if workers is not None:
            raise ConfigError("--workers is for one input: a batch runs its surveys side by side (--jobs)")
        if address and not _dask_installed():
            from fieldsize.batch.cluster import INSTALL_HINT

            raise fail(INSTALL_HINT)
        _survey_batch(specs, profile, out, max_frames, no_rerun, quiet, overrides or [], jobs, redo, address)
        return
    for flag, given in (("--redo", redo), ("--jobs", jobs is not None)):
        if given:
            raise ConfigError(f"{flag} is for a batch (several inputs); for one input, --overwrite replaces its run")
    _survey_one(specs[0] if specs else None, profile, out, max_frames, no_rerun, quiet, overrides, overwrite, workers)


def _dask_installed() -> bool:
    from importlib.util import find_spec

    try:
        return find_spec("dask.distributed") is not None
    except (ImportError, ValueError):  # dask itself missing, or a module set to None (as tests do)
        return False


def _survey_one(
    input: str | None, profile: str, out: Path | None, max_frames: int | None, no_rerun: bool, quiet: bool,
    overrides: list[str] | None, overwrite: bool, workers: int | None = None,
) -> None:
    from fieldsize.sources.resolve import resolve_source

    input_spec = input if input is not None else _sample_input()
    resolve_source(input_spec)  # a missing or unknown input is told before the survey's heavy imports

    from fieldsize.cli.progress import SurveyProgress, expected_frames
    from fieldsize.survey import survey

    out_dir = out or default_out_dir()
    progress = SurveyProgress(err_console, quiet=quiet)

    def on_start(source: Any) -> None:
        progress.start(expected_frames(source.info, max_frames))

    def on_frame(result: FrameResult, stats: SurveyStats) -> None:
        progress.advance(stats.fps, stats.detections)

    with progress:
        stats, outputs = survey(
            input_spec,
            profile,
            out_dir,
            on_frame=on_frame,
            on_start=on_start,
            max_frames=max_frames,
            rerun=False if no_rerun else None,
            on_warning=lambda text: err_console.print(f"[yellow]warning:[/] {text}", emoji=False),
            overrides=overrides or (),
            overwrite=overwrite,
            workers=workers,
        )
    console.print(summary_table(stats, outputs))


def _survey_batch(
    specs: list[str], profile: str, out: Path | None, max_frames: int | None, no_rerun: bool, quiet: bool,
    overrides: list[str], jobs: int | None, redo: bool, cluster: str | None,
) -> None:
    from fieldsize.batch.runner import run_batch
    from fieldsize.cli.batch_progress import BatchProgress

    out_dir = out or Path("fieldsize-runs") / time.strftime("batch-%Y%m%d-%H%M%S")
    with BatchProgress(err_console, quiet=quiet) as progress:
        outcome = run_batch(specs, profile, out_dir, overrides=overrides, max_frames=max_frames,
                            rerun=False if no_rerun else None, jobs=jobs, redo=redo, cluster=cluster, display=progress,
                            warn=lambda text: err_console.print(f"[yellow]warning:[/] {text}", emoji=False))
    console.print(batch_table(outcome.runs))
    counts = ", ".join(f"{outcome.count(status)} {status}" for status in
                       ("complete", "skipped", "failed", "refused", "interrupted") if outcome.count(status))
    summary = f"{len(outcome.runs)} runs: {counts}; batch manifest {outcome.batch_file}"
    if outcome.interrupted:
        err_console.print(f"interrupted: {summary}; every finished run is intact, run the same command again "
                          "to survey the rest", markup=False, emoji=False)
        raise typer.Exit(130)
    if not outcome.ok:
        bad = [r.name for r in outcome.runs if not r.ok]
        raise fail(f"{len(bad)} of {len(outcome.runs)} runs did not complete ({', '.join(bad)}): {summary}")
    console.print(summary, markup=False, emoji=False)


def batch_table(runs: list[RunEntry]) -> Table:
    from rich.table import Table

    table = Table(title="batch summary", show_header=True, header_style="bold")
    for name, justify in (("run", "left"), ("status", "left"), ("frames", "right"), ("detections", "right"),
                          ("fruit", "right")):
        table.add_column(name, justify=justify)  # type: ignore[arg-type]
    for run in runs:
        table.add_row(escape(run.name), escape(run.status), *(str(v) if v is not None else "-"
                                                             for v in (run.frames, run.detections, run.fruits)))
    return table
