"""The CLI's edge: the only place domain errors become one printed line and an exit code."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

import typer
from rich.console import Console

from fieldsize.errors import FieldsizeError

F = TypeVar("F", bound=Callable[..., Any])

err_console = Console(stderr=True, highlight=False, soft_wrap=True)
console = Console(highlight=False)


def fail(message: str, code: int = 1) -> typer.Exit:
    err_console.print(f"[bold red]error:[/] {message}", markup=True, emoji=False)
    return typer.Exit(code)


def handle_errors(func: F) -> F:
    """Print a FieldsizeError as `error: <message>` and exit 1; Ctrl-C exits 130 with a short note."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except FieldsizeError as exc:
            raise fail(str(exc).replace("\n", " ")) from None
        except KeyboardInterrupt:
            err_console.print("interrupted: everything measured so far has been written", emoji=False)
            raise typer.Exit(130) from None

    return wrapper  # type: ignore[return-value]
