"""capdet-mc command line: ``solve``, and the commands registered by ``campaign`` and ``report``.

Bad input (YAML, URDF, options) is one line on stderr naming the file/field and what was expected,
exit code 2, no traceback.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import typer

from .config import ConfigError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Simultaneous capture and detumble guidance (Virgili-Llop & Romano 2019) and Monte Carlo campaigns.",
)


def fail(message: str, code: int = 2) -> None:
    """Print one error line and exit (code 2 = bad input)."""
    typer.echo(f"capdet-mc: error: {message}", err=True)
    raise typer.Exit(code)


def guarded(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Turn ConfigError into one line and exit code 2."""
    import functools

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except ConfigError as e:
            fail(str(e))

    return wrapper


def _register_subcommands() -> None:
    from . import solve_cli

    solve_cli.register(app)
    for mod in ("capdet_mc.campaign.cli", "capdet_mc.report.cli"):
        try:
            module = __import__(mod, fromlist=["register"])
        except ModuleNotFoundError as e:
            if e.name != mod:
                raise
            continue
        module.register(app)


def main() -> None:
    """Entry point. Usage errors (unknown option, a value of the wrong type) are one line, exit 2."""
    try:  # typer >= 0.25 vendors click
        from typer._click import exceptions as click_exc  # type: ignore[import-not-found]
    except ImportError:  # pragma: no cover
        from click import exceptions as click_exc

    _register_subcommands()
    try:
        rc = app(standalone_mode=False)
    except ConfigError as e:  # commands are wrapped with guarded(); this catches anything else
        typer.echo(f"capdet-mc: error: {e}", err=True)
        sys.exit(2)
    except click_exc.UsageError as e:
        where = f"{e.ctx.command_path}: " if e.ctx is not None else ""
        typer.echo(f"capdet-mc: error: {where}{' '.join(e.format_message().split())}", err=True)
        sys.exit(2)
    except click_exc.Abort:
        typer.echo("capdet-mc: aborted", err=True)
        sys.exit(130)
    sys.exit(rc if isinstance(rc, int) else 0)
