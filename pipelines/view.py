"""Stage `view`: open the Rerun recordings of an artifact directory (or print how to, without a display)."""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from pipelines._cli import one_line_errors
from safegil_data.errors import SafegilError


@dataclass(frozen=True)
class ViewConfig:
    paths: tuple[Path, ...]  # .rrd files or directories holding some (e.g. a guided and a vanilla dataset)
    spawn: bool | None = None  # None = spawn the viewer only when a display is available


def recordings(path: Path) -> list[Path]:
    if path.is_file() and path.suffix == ".rrd":
        return [path]
    if not path.exists():
        raise SafegilError(f"{str(path)!r} does not exist")
    found = sorted(path.rglob("*.rrd")) if path.is_dir() else []
    if not found:
        raise SafegilError(f"no .rrd recording in {str(path)!r}")
    return found


def has_display() -> bool:
    return sys.platform in ("darwin", "win32") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def viewer_command(files: list[Path]) -> list[str]:
    viewer = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    return [viewer, *map(str, files)]


def run(config: ViewConfig) -> Path:
    files = [f for p in config.paths for f in recordings(Path(p))]
    command = viewer_command(files)
    spawn = has_display() if config.spawn is None else config.spawn
    if spawn:
        viewer = subprocess.Popen(command, start_new_session=True)
        note = "" if has_display() else "; no display was found (DISPLAY, WAYLAND_DISPLAY unset): it may show nothing"
        typer.echo(f"started the Rerun viewer (pid {viewer.pid}) on {len(files)} recording(s){note}")
    else:
        typer.echo("no display here; open the recording(s) on a machine with one:")
        typer.echo("  " + shlex.join(command))
        typer.echo("or serve them to a browser:  " + shlex.join([*command, "--web-viewer"]))
    return files[0]


@one_line_errors
def view_command(
    paths: Annotated[list[Path], typer.Argument(help="One or more .rrd files or directories with recordings.")],
    spawn: Annotated[bool | None, typer.Option("--spawn/--no-spawn", help="Force or forbid opening the viewer.")
                     ] = None,
) -> None:
    """Open an artifact's Rerun recordings (.rrd) in the viewer, or print the command without a display."""
    run(ViewConfig(paths=tuple(paths), spawn=spawn))
