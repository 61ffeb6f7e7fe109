"""Shared pieces of the typer adapters: one-line errors, clean exits on SIGINT/SIGTERM, the device option."""

from __future__ import annotations

import functools
import inspect
import json
import signal
import sys
from collections.abc import Callable
from pathlib import Path

import typer

from safegil_data.errors import SafegilError


def int_list(flag: str, text: str) -> tuple[int, ...]:
    """A comma-separated integer flag (``--seeds 0,1,2``), or a one-line error naming it."""
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise SafegilError(f"{flag}={text!r} must be comma-separated integers, e.g. 0,1,2") from None


def check_replay_alone(command: Callable, arguments: dict, allowed: set[str]) -> None:
    """``--config`` replays every setting: a flag given beside it (other than ``allowed``, which shape no result)
    is an error naming it. ``arguments``: the command's ``locals()`` before anything else is bound."""
    given = [f"--{name.replace('_', '-')}" for name, parameter in inspect.signature(command).parameters.items()
             if name not in allowed and arguments[name] != parameter.default]
    if given:
        raise SafegilError(f"--config replays every setting; drop {', '.join(given)}")


def recorded_config(path: Path, file_name: str, stage: str) -> dict:
    """The ``config`` section that ``stage`` recorded in ``file_name`` (``path`` is the file or its directory)."""
    path = Path(path)
    if path.is_dir():
        path = path / file_name
    try:
        return json.loads(path.read_text())["config"]
    except FileNotFoundError:
        raise SafegilError(f"--config {str(path)!r} does not exist") from None
    except (ValueError, KeyError, TypeError) as err:
        raise SafegilError(f"--config {str(path)!r} is not a {file_name} written by `safegil {stage}` "
                           f"({err!r})") from None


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
