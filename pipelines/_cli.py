"""Shared pieces of the typer adapters: one-line errors, clean exits on SIGINT/SIGTERM, the device option."""

from __future__ import annotations

import functools
import signal
import sys
from collections.abc import Callable

import typer

from safegil_data.errors import SafegilError


def int_list(flag: str, text: str) -> tuple[int, ...]:
    """A comma-separated integer flag (``--seeds 0,1,2``), or a one-line error naming it."""
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise SafegilError(f"{flag}={text!r} must be comma-separated integers, e.g. 0,1,2") from None


class Terminated(KeyboardInterrupt):
    """SIGTERM (what `timeout`, schedulers and container stops send), unwound like Ctrl-C so staging is removed."""


def _raise_terminated(signum, frame) -> None:
    raise Terminated()


def one_line_errors(command: Callable) -> Callable:
    """Turn a SafegilError (bad user input) into `error: <message>` on stderr and exit status 2; Ctrl-C (130)
    and SIGTERM (143) unwind every staged output, so an interrupted run leaves nothing behind."""

    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
        try:
            return command(*args, **kwargs)
        except SafegilError as err:
            typer.echo(f"error: {err}", err=True)
            raise typer.Exit(2) from None
        except Terminated:
            typer.echo("terminated: nothing was written", err=True)
            sys.exit(143)
        except KeyboardInterrupt:
            typer.echo("interrupted: nothing was written", err=True)
            sys.exit(130)
        finally:
            signal.signal(signal.SIGTERM, previous)

    return wrapper
