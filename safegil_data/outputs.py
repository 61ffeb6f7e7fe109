"""Writing artifacts safely: staged into a hidden sibling directory, moved into place only when complete.

Every staging area (``.NAME.partial-*``, and the scratch area of on-policy rounds, ``.NAME.rounds-*``) holds a
lock file that its run keeps ``flock``-ed while it lives. The kernel drops the lock when the process dies, however
it dies (kill -9 included), so a later run can tell a live writer from a dead one's leftovers without guessing
from pids.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import json
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

from safegil_data.errors import SafegilError

LOCK_FILE = "lock"
JOURNAL = "journal"  # inside a staging area: finished pieces of a resumable run (collect --resume)
STAGING_KINDS = ("partial", "rounds", "dagger")  # hidden areas a run keeps beside its target ("dagger": older runs')
UNLOCKED_GRACE_S = 30.0  # an area younger than this with no lock file yet may be a run that is starting up


def _present(path: Path) -> bool:
    return path.exists() or path.is_symlink()  # a dangling link is there too


def check_output_dir(out_dir: Path, overwrite: bool) -> None:
    if out_dir.exists() and not out_dir.is_dir():
        raise SafegilError(f"output path {str(out_dir)!r} is a file, not a directory; choose a directory path")
    if _present(out_dir) and not overwrite:
        raise SafegilError(f"output directory {str(out_dir)!r} already exists; pass --overwrite to replace it")


def check_not_overlapping(out_dir: Path, inputs: Iterable[Path | str | None]) -> None:
    """Refuse an output that is, contains or lies inside an input: replacing it would destroy the input."""
    out = Path(out_dir).resolve()
    for given in inputs:
        if given is None:
            continue
        path = Path(given).resolve()
        if out == path or out in path.parents or path in out.parents:
            raise SafegilError(f"--out {str(out_dir)!r} overlaps the input {str(given)!r} (it is, contains or lies "
                               "inside it); choose an output outside every input")


def journal_pieces(area: Path) -> int:
    """Finished pieces in a staging area's journal (0 when it has none): what ``--resume`` would continue from."""
    return sum(1 for _ in (area / JOURNAL).glob("*.pkl"))


def _area_is_live(area: Path) -> tuple[bool, str]:
    """(live, pid) of a staging area: live while its run holds the lock."""
    try:
        fd = os.open(area / LOCK_FILE, os.O_RDWR)
    except FileNotFoundError:
        try:
            young = time.time() - area.stat().st_mtime < UNLOCKED_GRACE_S
        except FileNotFoundError:  # its run finished and removed it meanwhile
            return False, "?"
        return young, "?"
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True, os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
    else:  # unlocked: dead, unless its run made the file and has not locked it yet (no pid written)
        starting = not os.pread(fd, 32, 0) and time.time() - os.fstat(fd).st_mtime < UNLOCKED_GRACE_S
        return starting, "?"
    finally:
        os.close(fd)  # closing drops the probe's lock, if it took one


def claim_staging_areas(out_dir: Path, *, keep_journals: bool = False) -> list[Path]:
    """Fail if a live run is writing ``out_dir``; remove (and say so, in one line) what dead runs left behind.

    ``keep_journals``: dead areas that hold a journal of finished work are returned instead of removed.
    """
    parent = out_dir.parent
    if not parent.is_dir():
        return []
    prefixes = tuple(f".{out_dir.name}.{kind}-" for kind in STAGING_KINDS)
    stale, journaled = [], []
    for area in sorted(p for p in parent.iterdir() if p.name.startswith(prefixes) and p.is_dir()):
        live, pid = _area_is_live(area)
        if live:
            raise SafegilError(f"another run (pid {pid}) is writing {str(out_dir)!r} (staging area {area.name}); "
                               "wait for it to finish or choose another --out")
        (journaled if keep_journals and journal_pieces(area) else stale).append(area)
    for area in stale:
        _restore_replaced(area, out_dir)
        shutil.rmtree(area, ignore_errors=True)
    if stale:
        print(f"note: removed {len(stale)} stale staging area(s) of {str(out_dir)!r} left by a run that was killed "
              f"({', '.join(a.name for a in stale)})", file=sys.stderr)
    return journaled


def _check_alone(out_dir: Path, own: Path) -> None:
    """After locking ``own``: fail if another process's live area for ``out_dir`` exists too. Two runs that passed
    the start check in the same instant both see each other here and both stop, neither having written anything;
    areas of this process (a collection's scratch beside its own output) are not another run."""
    prefixes = tuple(f".{out_dir.name}.{kind}-" for kind in STAGING_KINDS)
    for area in sorted(p for p in out_dir.parent.iterdir() if p.name.startswith(prefixes) and p != own):
        live, pid = _area_is_live(area)
        if live and pid != str(os.getpid()):
            raise SafegilError(f"another run (pid {pid}) started writing {str(out_dir)!r} at the same time (staging "
                               f"area {area.name}); wait for it to finish or choose another --out")


def _restore_replaced(area: Path, out_dir: Path) -> None:
    """A run killed between moving the old output aside and moving its own in leaves the old one in its area:
    put it back rather than delete the only copy."""
    replaced = area / "replaced"
    if replaced.is_dir() and not _present(out_dir):
        os.rename(replaced, out_dir)


@contextlib.contextmanager
def locked_area(out_dir: Path, kind: str, *, take_over: Path | None = None,
                keep_journal: bool = False) -> Iterator[Path]:
    """A hidden, locked directory ``.NAME.<kind>-XXXX`` beside ``out_dir``, removed on every exit path.

    ``take_over``: a dead run's area to lock and continue in (``--resume``) instead of a new one.
    ``keep_journal``: a run that fails or is interrupted leaves the area (unlocked, so visibly dead) when its
    journal holds finished pieces, for ``--resume``.
    """
    if take_over is not None:
        area = take_over
    else:
        try:
            out_dir.parent.mkdir(parents=True, exist_ok=True)
            area = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.{kind}-", dir=out_dir.parent))
        except OSError as err:
            raise SafegilError(f"cannot write beside {str(out_dir)!r}: {err.strerror or err}") from None
    fd = os.open(area / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # blocking: a probing run holds it for microseconds at most
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        _check_alone(out_dir, area)
        yield area
    except BaseException:
        if keep_journal and journal_pieces(area):
            os.close(fd)
            fd = -1
            print(f"note: the finished pieces stay in {str(area)!r}; rerun with --resume to continue from them",
                  file=sys.stderr)
        raise
    finally:
        if fd >= 0:
            shutil.rmtree(area, ignore_errors=True)
            os.close(fd)


@contextlib.contextmanager
def staged_output(out_dir: Path, *, overwrite: bool = False, create: bool = True,
                  inputs: Iterable[Path | str | None] = (), resume: bool | None = None) -> Iterator[Path]:
    """Yield a staging directory beside ``out_dir``; on success it takes ``out_dir``'s place, on any error it goes.

    An interrupted run (Ctrl-C, SIGTERM, kill -9) leaves ``out_dir`` as it was: never a half-written artifact.
    Only what was checked at the start is ever replaced: a directory that appears at ``out_dir`` while the run
    works is an error at the end, not deleted, and a second run for the same target fails at its start.
    ``create=False`` yields a path that does not exist yet (for writers that insist on creating their root).
    ``inputs`` are paths the run reads: an ``out_dir`` overlapping any of them is refused.

    ``resume`` (a run that journals finished work in ``stage.parent / JOURNAL``): None, the run keeps no journal;
    False, a killed run's journal is an error naming it (never reused or deleted silently); True, the run
    continues in that area (its journal kept, its unfinished output removed).
    """
    out_dir = Path(out_dir)
    check_not_overlapping(out_dir, inputs)
    # first: it may put back an output a killed run had moved aside
    journaled = claim_staging_areas(out_dir, keep_journals=resume is not None)
    if journaled and not resume:
        raise SafegilError(f"a killed run left {journal_pieces(journaled[0])} finished piece(s) of {str(out_dir)!r} in "
                           f"{str(journaled[0])!r}; pass --resume to continue from them, or delete that directory "
                           "to start over")
    if len(journaled) > 1:
        raise SafegilError(f"{len(journaled)} killed runs left journals for {str(out_dir)!r} "
                           f"({', '.join(a.name for a in journaled)}); delete all but the one to resume")
    check_output_dir(out_dir, overwrite)
    existed = _present(out_dir)
    take_over = journaled[0] if journaled else None
    with locked_area(out_dir, "partial", take_over=take_over, keep_journal=resume is not None) as holder:
        stage = holder / out_dir.name
        if take_over is not None and _present(stage):
            shutil.rmtree(stage)  # the killed run's unfinished output; its journal stays
        if resume is not None:
            (holder / JOURNAL).mkdir(exist_ok=True)
        if create:
            stage.mkdir()
        yield stage
        if _present(out_dir):
            if not existed:
                raise SafegilError(f"{str(out_dir)!r} appeared while this run was working; it was left untouched "
                                   "and this run's result discarded (rerun with --overwrite to replace it)")
            os.rename(out_dir, holder / "replaced")  # checked at the start and --overwrite given: goes with holder
        try:
            os.rename(stage, out_dir)  # fails on a non-empty directory that appeared since the check above
        except BaseException as err:  # a signal between the two renames included: the old output goes back
            kept = ""
            if (holder / "replaced").exists():
                if not _present(out_dir):
                    os.rename(holder / "replaced", out_dir)
                else:  # never lose the replaced output to this race
                    kept_at = out_dir.with_name(f"{out_dir.name}.replaced-{os.getpid()}")
                    os.rename(holder / "replaced", kept_at)
                    kept = f"; the output it was to replace is kept at {str(kept_at)!r}"
            if not isinstance(err, OSError):
                raise
            raise SafegilError(f"{str(out_dir)!r} appeared while this run was moving its result into place; it was "
                               f"left untouched{kept}") from None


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
