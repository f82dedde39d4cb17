"""`fieldsize profiles list|check`: which profiles are found where, and whether one would survey."""

from __future__ import annotations

from typing import Annotated

import typer

from fieldsize.cli.edge import console, handle_errors

app = typer.Typer(help="List the profiles found and check one without surveying.", no_args_is_help=True)


@app.command("list")
@handle_errors
def list_profiles() -> None:
    """Every profile found in $FIELDSIZE_PROFILE_PATH, ./profiles and installed packages; the first of a name wins."""
    from rich.markup import escape
    from rich.table import Table

    from fieldsize import profile as profiles
    from fieldsize.errors import ConfigError
    from fieldsize.profile_files import profile_files, search_dirs

    table = Table(show_header=True, header_style="bold")
    for column in ("name", "description", "from", "file"):
        table.add_column(column)
    for found in profile_files():
        try:
            description = escape(profiles.load(str(found.path))[0].description)
        except ConfigError as exc:
            description = f"[red]invalid: {escape(str(exc))}[/]"
        name = f"[dim]{found.name} (shadowed)[/]" if found.shadowed else found.name
        table.add_row(name, description, found.origin, str(found.path))
    console.print(table)
    for broken in search_dirs():
        if broken.error is not None:
            console.print(f"[yellow]broken profile package[/] ({broken.origin}): {escape(broken.error)}")


@app.command("check")
@handle_errors
def check_profile(
    profile: Annotated[str, typer.Argument(metavar="PROFILE", help="Profile name or YAML path.")],
) -> None:
    """Validate a profile and load every plugin it names with its options, without surveying."""
    from fieldsize import profile as profiles

    prof, path = profiles.check(profile)
    plugins = [f"detector {prof.detector.name}", f"sampler {prof.sampler.name}", f"sizer {prof.sizer.name}"]
    if prof.tracker is not None:
        plugins.append(f"tracker {prof.tracker.name}")
    console.print(f"ok: {prof.name} ({path}): {', '.join(plugins)}", soft_wrap=True, markup=False)
