"""Writing artifacts safely: staged into a hidden sibling directory, moved into place only when complete."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from safegil_data.errors import SafegilError


def check_output_dir(out_dir: Path, overwrite: bool) -> None:
    if out_dir.exists() and not overwrite:
        raise SafegilError(f"output directory {str(out_dir)!r} already exists; pass --overwrite to replace it")
    if out_dir.exists() and not out_dir.is_dir():
        raise SafegilError(f"output path {str(out_dir)!r} exists and is not a directory")


@contextlib.contextmanager
def staged_output(out_dir: Path, *, overwrite: bool = False, create: bool = True) -> Iterator[Path]:
    """Yield a staging directory beside ``out_dir``; on success it replaces ``out_dir``, on any error it goes.

    An interrupted run (Ctrl-C included) leaves ``out_dir`` as it was: never a half-written artifact.
    ``create=False`` yields a path that does not exist yet (for writers that insist on creating their root).
    """
    out_dir = Path(out_dir)
    check_output_dir(out_dir, overwrite)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    holder = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.partial-", dir=out_dir.parent))
    stage = holder / out_dir.name
    if create:
        stage.mkdir()
    try:
        yield stage
        if out_dir.exists():
            shutil.rmtree(out_dir)
        stage.rename(out_dir)
    finally:
        shutil.rmtree(holder, ignore_errors=True)


def to_jsonable(value):
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    return value


def write_json(path: Path, data) -> Path:
    path.write_text(json.dumps(to_jsonable(data), indent=2) + "\n")
    return path
