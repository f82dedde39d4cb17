"""`fieldsize`: the Typer application. Each command group lives in its own module.

The command modules import only typer and light modules at the top and the rest in their command
bodies, so that `fieldsize --help` and `--version` start fast (tests/test_cli_startup.py).
"""

from __future__ import annotations

from typing import Any

import typer
from typer.core import TyperOption

from fieldsize import __version__
from fieldsize.heap import limit_malloc_arenas
from fieldsize.cli import bench, calibrate, export, fuse, plugins, profiles, record, review, survey, synth


def _flags_without_type() -> None:
    """Typer's rich help prints a type (`<bool>`) beside every option, flags included, although a flag takes
    no value: print none for flags (an explicit metavar still shows)."""
    typed = TyperOption.display_type_rich
    if getattr(typed, "fieldsize_flags_without_type", False):
        return

    def display_type_rich(self: TyperOption, ctx: Any) -> str | None:
        if self.is_flag and self.metavar is None:
            return None
        return typed(self, ctx)

    display_type_rich.fieldsize_flags_without_type = True  # type: ignore[attr-defined]
    TyperOption.display_type_rich = display_type_rich  # type: ignore[method-assign]


_flags_without_type()

# `-h` as well as `--help`, on every command: subcommands' contexts inherit the root's help option names.
CONTEXT_SETTINGS = {"help_option_names": ["-h", "--help"]}

app = typer.Typer(
    name="fieldsize",
    help="Measure fruit position and size with depth cameras: calibrate, survey, export, review.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    context_settings=CONTEXT_SETTINGS,
)
app.command("survey")(survey.survey_command)
app.command("synth")(synth.synth_command)
app.command("record")(record.record_command)
app.command("export")(export.export_command)
app.command("review")(review.review_command)
app.command("fuse")(fuse.fuse_command)
app.add_typer(plugins.app, name="plugins")
app.add_typer(profiles.app, name="profiles")
app.add_typer(bench.app, name="bench")
app.add_typer(calibrate.app, name="calibrate")


def _version(value: bool) -> None:
    if value:
        typer.echo(f"fieldsize {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
) -> None:
    pass


def main() -> None:
    limit_malloc_arenas()  # first, before an import starts threads: glibc fixes its arena limit then
    app()


if __name__ == "__main__":
    main()
