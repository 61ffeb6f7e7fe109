"""Finished episodes of a long collection, kept as they complete so that a killed run can be resumed.

Each episode is one pickle written atomically (temporary file, fsync, rename) into the staging area's journal,
beside the settings of the run that wrote it; ``finished()`` returns the contiguous run of episodes 0..k-1.
The files are written and read by safegil itself, inside a directory only this user's runs write.
"""

from __future__ import annotations

import json
import os
import pickle
from pathlib import Path

from safegil_data.errors import SafegilError

SETTINGS = "settings.json"


class EpisodeJournal:
    def __init__(self, directory: Path, settings: dict) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        path = self.directory / SETTINGS
        if path.exists():
            before = json.loads(path.read_text())
            if before != settings:
                key = _first_difference(before, settings)
                raise SafegilError(f"--resume: the killed run in {str(self.directory.parent)!r} was made with other "
                                   f"settings ({key}); rerun its exact command, or delete that directory")
        else:
            _atomic_write(path, (json.dumps(settings, indent=2, sort_keys=True) + "\n").encode())

    def _path(self, index: int) -> Path:
        return self.directory / f"episode-{index:06d}.pkl"

    def add(self, episode) -> None:
        _atomic_write(self._path(episode.index), pickle.dumps(episode, protocol=pickle.HIGHEST_PROTOCOL))

    def finished(self) -> list:
        episodes = []
        while self._path(len(episodes)).exists():
            episodes.append(pickle.loads(self._path(len(episodes)).read_bytes()))
        return episodes


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _first_difference(a, b, prefix: str = "") -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if a.get(key) != b.get(key):
                return _first_difference(a.get(key), b.get(key), f"{prefix}{key}.")
    return f"{prefix.rstrip('.')}: {a!r} then, {b!r} now"
