"""Shared pieces of the typer adapters: one-line errors and the device option."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable

import typer

from safegil_data.errors import SafegilError


def one_line_errors(command: Callable) -> Callable:
    """Turn a SafegilError (bad user input) into `error: <message>` on stderr and exit status 2."""

    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except SafegilError as err:
            typer.echo(f"error: {err}", err=True)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            typer.echo("interrupted: nothing was written", err=True)
            sys.exit(130)

    return wrapper
