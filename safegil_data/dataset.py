"""Demonstrations as LeRobot v3.0 datasets: features, the fast state-only write path, metadata, reading back.

Writing goes through lerobot's own ``LeRobotDataset.create`` / ``save_episode`` / ``finalize``. Its per-episode
path spends most of its time on work a state-only dataset does not need: an image-embedding pass, a content
hash of each episode's temporary table, and a DataFrame lookup of the task index for every frame. The fast
path skips or memoizes those three (``state_only_fast_path``, ``DatasetWriter(fast=True)``);
``tests/test_dataset.py`` and ``safegil bench write`` check that both routes write the same files.
"""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from safegil_data.card import write_card
from safegil_data.collection import TERMINATIONS, Episode
from safegil_data.dataset_files import RECORDING, SAFEGIL_DIR
from safegil_data.errors import SafegilError
from safegil_data.outputs import write_json
from safegil_data.patching import swapped
from safegil_data.systems.task import TaskSystem

EPISODE_PREFIX = "safegil/"  # extra columns of meta/episodes/*.parquet
FRAME_FEATURES = ("observation.state", "observation.environment_state", "action", "disturbance",
                  "applied_action", "safety_margin", "disturbance_bound")


def quiet_lerobot() -> None:
    """Without the torchcodec/FFmpeg traceback lerobot logs at import: safegil stores no video. (Offline mode is
    safegil's commands' business, set by the CLI: importing the library or the policy plugin never changes it.)"""
    logging.getLogger("lerobot.utils.import_utils").setLevel(logging.ERROR)


def features_for(system: TaskSystem) -> dict:
    controls = list(system.control_names)
    return {
        "observation.state": {"dtype": "float32", "shape": (system.n_obs,), "names": list(system.observation_names)},
        "observation.environment_state": {"dtype": "float32", "shape": (system.nx,),
                                          "names": list(system.state_names)},
        "action": {"dtype": "float32", "shape": (system.nu,), "names": controls},
        "disturbance": {"dtype": "float32", "shape": (system.nu,), "names": controls},
        "applied_action": {"dtype": "float32", "shape": (system.nu,), "names": controls},
        "safety_margin": {"dtype": "float32", "shape": (1,), "names": ["l_m"]},
        "disturbance_bound": {"dtype": "float32", "shape": (system.nu,), "names": controls},
    }


def fps_of(system: TaskSystem) -> int:
    fps = round(1.0 / system.dt)
    if abs(fps * system.dt - 1.0) > 1e-6:
        raise ValueError(f"{system.name}: dt={system.dt} s is not 1/integer; LeRobot needs an integer fps")
    return fps


@contextlib.contextmanager
def state_only_fast_path(features: dict) -> Iterator[None]:
    """Skip two passes of lerobot's per-episode write that do nothing for a state-only dataset.

    - ``embed_images``: a per-row ``datasets.map`` that embeds image bytes; without images it is the identity.
    - the content hash (dill pickling of the whole table) that ``datasets.Dataset`` computes as the cache
      fingerprint of each episode's temporary dataset; nothing is cached, and nothing of it reaches the files,
      so a random fingerprint (what ``datasets`` uses for unhashable transforms) serves.
    """
    import datasets.arrow_dataset as arrow_dataset
    import lerobot.datasets.dataset_writer as writer
    from datasets.fingerprint import generate_random_fingerprint

    if any(ft["dtype"] in ("image", "video") for ft in features.values()):
        yield
        return
    with swapped(writer, "embed_images", lambda dataset: dataset), \
            swapped(arrow_dataset, "generate_fingerprint", lambda dataset: generate_random_fingerprint()):
        yield


# Columns only some methods' episodes have, and what a merge stores for the other episodes (JSON null).
OPTIONAL_EPISODE_COLUMNS = {f"{EPISODE_PREFIX}noise_covariance": "null"}


def episode_metadata(episode: Episode) -> dict:
    """The extra per-episode columns (one schema for every episode)."""
    return {
        f"{EPISODE_PREFIX}seed": int(episode.seed),
        f"{EPISODE_PREFIX}termination": episode.termination,
        f"{EPISODE_PREFIX}obstacles": json.dumps([[o.x, o.y, o.radius] for o in episode.scene.obstacles]),
        f"{EPISODE_PREFIX}scene": json.dumps(episode.scene.to_dict()),
        f"{EPISODE_PREFIX}min_safety_margin_m": float(episode.safety_margin.min()),
        f"{EPISODE_PREFIX}final_state": json.dumps([float(v) for v in episode.final_state]),
        f"{EPISODE_PREFIX}round": int(episode.extra.get("round", 0)),  # DAgger's or DART's round; else 0
        # DART's noise covariance (nu x nu) for its episodes only: other datasets keep their schema
        **({f"{EPISODE_PREFIX}noise_covariance": json.dumps(episode.extra["noise_covariance"])}
           if "noise_covariance" in episode.extra else {}),
    }


def episode_buffer(episode: Episode, episode_index: int, fps: int, task: str) -> dict:
    length = episode.length
    return {
        "size": length, "task": [task] * length, "episode_index": episode_index,
        "frame_index": np.arange(length), "timestamp": (np.arange(length) / fps).astype(np.float32),
        "index": np.zeros(length, np.int64), "task_index": np.zeros(length, np.int64),  # set by lerobot
        "observation.state": episode.observation, "observation.environment_state": episode.state,
        "action": episode.action, "disturbance": episode.disturbance, "applied_action": episode.applied_action,
        "safety_margin": episode.safety_margin.reshape(length, 1), "disturbance_bound": episode.disturbance_bound,
    }


class FinishOrAbandon:
    """A writer used in a ``with`` block: ``close`` (the output is complete) when the block ends normally,
    ``abandon`` (let go, raise nothing) after an error or an interrupt."""

    def __enter__(self):
        return self

    def __exit__(self, kind, error, traceback) -> None:
        if kind is None:
            self.close()
        else:
            self.abandon()


class DatasetWriter(FinishOrAbandon):
    """Streams finished episodes into a new LeRobot dataset at ``root`` (which must not exist yet)."""

    def __init__(self, root: Path, repo_id: str, system: TaskSystem, task: str, *, fast: bool = True) -> None:
        quiet_lerobot()
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        self.features = features_for(system)
        self.fps = fps_of(system)
        self.task = task
        self._fast = state_only_fast_path(self.features) if fast else contextlib.nullcontext()
        self._fast.__enter__()
        try:
            self.dataset = LeRobotDataset.create(repo_id=repo_id, fps=self.fps, features=self.features, root=root,
                                                 robot_type=system.name, use_videos=False)
        except BaseException:
            self._fast.__exit__(None, None, None)  # the writer's patches never outlive its own calls
            raise
        self.root = Path(root)
        self._pending: dict = {}
        original = self.dataset.meta.save_episode

        def save_with_metadata(episode_index, episode_length, episode_tasks, episode_stats, metadata):
            return original(episode_index, episode_length, episode_tasks, episode_stats,
                            {**metadata, **self._pending})

        self.dataset.meta.save_episode = save_with_metadata
        if fast:
            # lerobot looks the task index up in a DataFrame once per frame; an index never changes once assigned.
            lookup, known = self.dataset.meta.get_task_index, {}

            def task_index(task: str):
                if task not in known:
                    index = lookup(task)
                    if index is None:
                        return None
                    known[task] = index
                return known[task]

            self.dataset.meta.get_task_index = task_index
        self.count = 0

    def add(self, episode: Episode, metadata: dict | None = None) -> None:
        """``metadata``: the episode's ``safegil/*`` columns as they are to be stored (default: computed from the
        episode; an edited dataset passes its source's, so nothing is recomputed from float32 frames)."""
        self._pending = episode_metadata(episode) if metadata is None else metadata
        self.dataset.save_episode(episode_data=episode_buffer(episode, self.count, self.fps, self.task))
        self.count += 1

    def close(self) -> None:
        """Finalize the dataset: it is complete."""
        try:
            self.dataset.finalize()
        finally:
            self._fast.__exit__(None, None, None)
        sort_stats_keys(self.root)

    def abandon(self) -> None:
        """Release the writer after an error or an interrupt without finishing the dataset. Its files go with the
        staging area, and they may be cut mid-write (a SIGTERM during ``save_episode``), so nothing here may raise
        and hide what stopped the run."""
        try:
            with contextlib.suppress(Exception):
                self.dataset.finalize()  # closes its open parquet files
        finally:
            self._fast.__exit__(None, None, None)


def sort_stats_keys(root: Path) -> None:
    """Rewrite meta/stats.json with sorted keys: lerobot builds it from a set, so its key order follows Python's
    hash randomization and two identical runs would differ in bytes. Same format otherwise (lerobot's write_json)."""
    path = Path(root) / "meta" / "stats.json"
    if path.is_file():
        stats = json.loads(path.read_text(encoding="utf-8"))
        with open(path, "w", encoding="utf-8") as f:
            json.dump(stats, f, indent=4, ensure_ascii=False, sort_keys=True)


class DatasetOutput(FinishOrAbandon):
    """What a stage writes for a sequence of episodes, kept in step: the LeRobot dataset, its Rerun recording
    (``recording_id`` None: none) and the summary counts; ``finish`` adds config.json, summary.json and the card."""

    def __init__(self, root: Path, repo_id: str, system: TaskSystem, task: str, *, recording_id: str | None,
                 fast: bool = True) -> None:
        self.root, self.repo_id, self.system = Path(root), repo_id, system
        self.writer = DatasetWriter(root, repo_id, system, task, fast=fast)
        self.summary: dict = {"terminations": dict.fromkeys(TERMINATIONS, 0), "frames": 0, "episodes": 0}
        self.recorder = None
        try:
            (self.root / SAFEGIL_DIR).mkdir()
            if recording_id is not None:
                from safegil_data.recording import CollectionRecorder

                self.recorder = CollectionRecorder(self.root / SAFEGIL_DIR / RECORDING, recording_id,
                                                   system.control_names, model_view=system.has_model_view)
        except BaseException:
            self.writer.abandon()
            raise
        self.started = time.perf_counter()  # after lerobot's import (seconds), which is not the stage's work

    def add(self, episode: Episode, metadata: dict | None = None) -> None:
        self.writer.add(episode, metadata)
        self.summary["frames"] += episode.length
        self.summary["episodes"] += 1
        self.summary["terminations"][episode.termination] += 1
        if self.recorder is not None:
            self.recorder.add_system_episode(self.system, episode)

    def close(self) -> None:
        """Finalize the dataset and the recording: both are complete."""
        try:
            self.writer.close()
        except BaseException:  # an interrupt while finishing: the recording only lets go, as in abandon
            self._let_recording_go()
            raise
        if self.recorder is not None:
            self.recorder.close()
        seconds = time.perf_counter() - self.started
        self.summary.update(seconds=seconds, frames_per_s=self.summary["frames"] / seconds)

    def abandon(self) -> None:
        """Release the dataset and the recording after an error or an interrupt (see ``DatasetWriter.abandon``)."""
        try:
            self.writer.abandon()
        finally:
            self._let_recording_go()

    def _let_recording_go(self) -> None:
        if self.recorder is not None:
            with contextlib.suppress(Exception):
                self.recorder.close()

    def finish(self, config: dict, resolved, edit: dict | None = None) -> None:
        """``config``: what safegil/config.json records; ``resolved``: the collection the card describes."""
        write_json(self.root / SAFEGIL_DIR / "config.json", config)
        write_json(self.root / SAFEGIL_DIR / "summary.json", self.summary)
        write_card(self.root, self.repo_id, self.system, resolved, self.summary, edit=edit)


def write_episodes(root: Path, repo_id: str, system: TaskSystem, task: str, episodes: Iterable[Episode], *,
                   fast: bool = True) -> Path:
    with DatasetWriter(root, repo_id, system, task, fast=fast) as writer:
        for episode in episodes:
            writer.add(episode)
    return root


def _episode_table(root: str | Path):
    """meta/episodes as stored (lerobot's columns and the safegil/* ones), once it is known to hold the latter."""
    import pandas as pd

    files = sorted(Path(root, "meta", "episodes").glob("*/*.parquet"))
    if not files:
        raise FileNotFoundError(f"{root} has no meta/episodes parquet: not a finalized LeRobot dataset")
    frame = pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)
    missing = [c for c in ("obstacles", "scene", "final_state", "termination") if EPISODE_PREFIX + c not in frame]
    if missing:
        raise SafegilError(f"dataset {str(root)!r} lacks the per-episode safegil metadata "
                           f"({', '.join(EPISODE_PREFIX + c for c in missing)} in meta/episodes): lerobot's editing "
                           "tools drop it (subset or merge with `safegil edit`, from datasets that still have it)")
    return frame


def read_episode_metadata(root: str | Path):
    """One row per episode: index, length, and the safegil columns (seed, termination, obstacles, ...)."""
    frame = _episode_table(root)
    keep = ["episode_index", "length"] + [c for c in frame.columns if c.startswith(EPISODE_PREFIX)]
    out = frame[keep].rename(columns=lambda c: c.removeprefix(EPISODE_PREFIX))
    for column in ("obstacles", "scene", "final_state"):
        out[column] = out[column].map(json.loads)
    return out.sort_values("episode_index").reset_index(drop=True)


def read_episodes(root: str | Path, indices: Iterable[int] | None = None) -> Iterator[tuple[Episode, dict]]:
    """The stored episodes (all, or ``indices`` in that order) as ``Episode`` objects, each with its ``safegil/*``
    columns exactly as stored; what ``DatasetWriter.add(episode, metadata)`` writes back unchanged."""
    from safegil_data.scenes import Scene

    root = Path(root)
    rows = _episode_table(root).set_index("episode_index")
    frames = read_frames(root)
    wanted = list(rows.index) if indices is None else list(indices)
    by_episode = {k: v for k, v in frames[frames["episode_index"].isin(wanted)].groupby("episode_index")}
    for index in wanted:
        row, table = rows.loc[index], by_episode[index].sort_values("frame_index")
        metadata = {c: _plain(row[c]) for c in rows.columns if c.startswith(EPISODE_PREFIX)}
        column = functools.partial(_stacked, table)
        extra = {"round": metadata.get(f"{EPISODE_PREFIX}round", 0)}
        if f"{EPISODE_PREFIX}noise_covariance" in metadata:
            extra["noise_covariance"] = json.loads(metadata[f"{EPISODE_PREFIX}noise_covariance"])
        yield Episode(
            index=int(index), seed=metadata[f"{EPISODE_PREFIX}seed"],
            scene=Scene.from_dict(json.loads(metadata[f"{EPISODE_PREFIX}scene"]), source=f"{root} episode {index}"),
            termination=metadata[f"{EPISODE_PREFIX}termination"], observation=column("observation.state"),
            state=column("observation.environment_state"), action=column("action"),
            disturbance=column("disturbance"), applied_action=column("applied_action"),
            safety_margin=column("safety_margin").reshape(-1), disturbance_bound=column("disturbance_bound"),
            final_state=np.asarray(json.loads(metadata[f"{EPISODE_PREFIX}final_state"])), extra=extra), metadata


def _stacked(table, name: str) -> np.ndarray:
    return np.stack(table[name].to_numpy())


def _plain(value):
    """A pandas cell as the Python value lerobot was given (numpy scalars back to int / float / str)."""
    return value.item() if isinstance(value, np.generic) else value


def differing_files(a: str | Path, b: str | Path) -> list[str]:
    """Relative paths whose content differs between two dataset roots (or exists in one only).

    Parquet files are compared as tables (pandas ``equals``), everything else byte for byte.
    """
    import pandas as pd

    a, b = Path(a), Path(b)
    files_a = {str(p.relative_to(a)) for p in a.rglob("*") if p.is_file()}
    files_b = {str(p.relative_to(b)) for p in b.rglob("*") if p.is_file()}
    differ = sorted(files_a ^ files_b)
    for rel in sorted(files_a & files_b):
        same = (pd.read_parquet(a / rel).equals(pd.read_parquet(b / rel)) if rel.endswith(".parquet")
                else (a / rel).read_bytes() == (b / rel).read_bytes())
        if not same:
            differ.append(rel)
    return differ


def read_frames(root: str | Path):
    """Every frame as a pandas DataFrame (vector features are numpy arrays per cell)."""
    import pandas as pd

    files = sorted(Path(root, "data").glob("*/*.parquet"))
    return pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)
