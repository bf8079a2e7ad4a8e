"""Error handling of the command line, in one place.

Bad input (YAML, URDF, options) is one line on stderr naming the file/field and what was expected,
exit code 2, no traceback.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NoReturn

import typer

from ..config import ConfigError


def fail(message: str, code: int = 2) -> NoReturn:
    """Print one error line and exit (code 2 = bad input)."""
    typer.echo(f"capdet-mc: error: {message}", err=True)
    raise typer.Exit(code)


def guarded(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Turn ConfigError into one line and exit code 2."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except ConfigError as e:
            fail(str(e))

    return wrapper
