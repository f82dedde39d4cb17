"""`fieldsize bench speed|accuracy`: the benchmarks whose output is saved in docs/benchmarks/."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Annotated

import typer

from fieldsize.cli.edge import console, handle_errors
from fieldsize.profile import DEFAULT_PROFILE

app = typer.Typer(help="Benchmarks: speed and accuracy (results go to docs/benchmarks/).", no_args_is_help=True)


def _command_line() -> str:
    return "fieldsize " + " ".join(shlex.quote(a) for a in sys.argv[1:])


@app.command("speed")
@handle_errors
def speed(
    input: Annotated[str | None, typer.Argument(help="Recording to survey (default: a cached synthetic 300-frame row).")] = None,
    profile: Annotated[str, typer.Option("--profile", "-p")] = DEFAULT_PROFILE,
    frames: Annotated[int, typer.Option("--frames", "-n", min=1)] = 300,
    write: Annotated[Path | None, typer.Option("--write", help="Also write the Markdown report here.")] = None,
) -> None:
    """Survey with logging on; print frames/s and ms per stage (decode, align, detect, sample, size, log)."""
    from fieldsize.bench.speed import run_speed

    result = run_speed(input, profile, frames)
    report = result.markdown(_command_line())
    typer.echo(report)
    if write is not None:
        write.parent.mkdir(parents=True, exist_ok=True)
        write.write_text(report, encoding="utf-8")
        console.print(f"wrote {write}")


@app.command("accuracy")
@handle_errors
def accuracy(
    scenario: Annotated[list[str], typer.Option("--scenario", "-s", help="Synthetic scenario(s) to score.")] = ["lab"],  # noqa: B006
    seeds: Annotated[list[int], typer.Option("--seed", help="Scene seeds (one recording each).")] = [0, 1, 2],  # noqa: B006
    frames: Annotated[int | None, typer.Option("--frames", "-n", min=1, help="Frames per recording.")] = None,
    method: Annotated[
        list[str] | None, typer.Option("--method", "-m", help="SAMPLER+SIZER, repeatable (default: the built-in set).")
    ] = None,
    write: Annotated[Path | None, typer.Option("--write", help="Also write the Markdown report here.")] = None,
) -> None:
    """RMSE and bias of X, Y, Z, height and width per method, location rate and ms per fruit."""
    from fieldsize.bench.accuracy import DEFAULT_METHODS, markdown, run_accuracy
    from fieldsize.errors import ConfigError

    pairs = list(DEFAULT_METHODS)
    if method:
        pairs = []
        for m in method:
            if "+" not in m:
                raise ConfigError(f"--method '{m}': expected SAMPLER+SIZER, e.g. kmeans-planar+depth-contour")
            s, z = m.split("+", 1)
            pairs.append((s, z))
    results = run_accuracy(scenario, seeds, frames, pairs)
    report = markdown(results, _command_line())
    typer.echo(report)
    if write is not None:
        write.parent.mkdir(parents=True, exist_ok=True)
        write.write_text(report, encoding="utf-8")
        console.print(f"wrote {write}")
