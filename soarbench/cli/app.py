"""The Typer app of ``soarbench``, its one-line errors and the bad-input exception."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any, NoReturn

import typer
from typer.core import TyperGroup


class _OneLineErrors(TyperGroup):
    """Click's own usage errors (a bad option value, a missing argument, an unknown option) as
    one ``error:`` line and exit code 2, as every error of soarbench's own checks, instead of
    Typer's multi-line panel; a Ctrl-C that no command handles as "interrupted" and exit code
    130 (Click's "Aborted!" and 1 would read as a failure); the rest as Typer does it."""

    # click's base of its usage errors: the one Typer's public BadParameter derives from (Typer
    # 0.2x ships its own copy of click, older ones use click's)
    _click_error: type[Exception] = next(
        c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException")

    def main(self, args: Sequence[str] | None = None, prog_name: str | None = None,
             complete_var: str | None = None, standalone_mode: bool = True,
             windows_expand_args: bool = True, **extra: Any) -> Any:
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, False, windows_expand_args, **extra)
        try:
            code = super().main(args, prog_name, complete_var, False, windows_expand_args, **extra)
        except self._click_error as exc:
            message = exc.format_message()  # type: ignore[attr-defined]
            if type(exc).__name__ == "NoArgsIsHelpError":  # no arguments: the help, not an error
                if message:  # (Typer's rich help has been printed already, and says nothing here)
                    typer.echo(message, err=True)
            else:
                typer.echo(f"error: {message}", err=True)
            sys.exit(exc.exit_code)  # type: ignore[attr-defined]
        except typer.Abort as exc:
            if isinstance(exc.__cause__ or exc.__context__, KeyboardInterrupt):  # Ctrl-C: as train
                typer.echo("interrupted", err=True)
                sys.exit(130)
            typer.echo("Aborted!", err=True)
            sys.exit(1)
        # typer.Exit(k) comes back as k; a command's own return value is never an exit code
        # (every command returns None and exits through typer.Exit)
        sys.exit(code if isinstance(code, int) and not isinstance(code, bool) else 0)


# markdown: a docstring's paragraphs are reflowed to the terminal (rich mode kept their source
# line breaks, so --help broke sentences mid-line); the help texts use no markdown syntax
app = typer.Typer(add_completion=False, no_args_is_help=True, cls=_OneLineErrors,
                  rich_markup_mode="markdown",
                  help="soarbench: resource-constrained RL for soaring gliders (IJRR 2015 repro).")



class UsageError(Exception):
    """Bad input: the message is the one line shown to the user (exit code 2)."""


def fail(message: str) -> NoReturn:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)
