"""Stage `edit`: subset or merge safegil datasets and keep what lerobot's editing tools drop.

``lerobot-edit-dataset`` (delete_episodes, split, merge) rewrites the episode table without the ``safegil/*``
columns (scene, seed, termination, ...) and leaves out the card and the ``safegil/`` folder, so every safegil stage
after it has nothing to read. This stage reads the chosen episodes back as episodes and writes them through the
collection's own writer, their ``safegil/*`` columns as stored: a subset of the first k episodes is the dataset
that collecting k episodes with the same seed writes (tested). A merge also stores, per episode, the method and
dataset it came from (``safegil/method``, ``safegil/source_repo_id``, ``safegil/source_episode``).
"""

from __future__ import annotations

import hashlib
import json
import shlex
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from pipelines._cli import one_line_errors
from safegil_data.dataset_files import SAFEGIL_DIR, check_dataset, safegil_config
from safegil_data.errors import SafegilError, check_repo_id
from safegil_data.outputs import check_not_overlapping, staged_output

ORIGIN_COLUMNS = ("method", "source_repo_id", "source_episode")  # added by a merge (kept when already there)


def episode_selection(text: str, total: int) -> tuple[int, ...]:
    """``--episodes``: comma-separated indices and half-open ranges ``a:b`` of a dataset with ``total`` episodes."""
    chosen: list[int] = []
    for part in text.split(","):
        lo, colon, hi = part.strip().partition(":")
        try:
            first = int(lo)
            stop = (int(hi) if hi else total) if colon else first + 1
        except ValueError:
            raise SafegilError(f"--episodes={text!r}: {part.strip()!r} must be an index or a range a:b of "
                               "episode indices, e.g. 0:40 or 0,3,7") from None
        if not 0 <= first < stop <= total:
            raise SafegilError(f"--episodes={text!r}: {part.strip()!r} must lie in 0:{total} (the dataset has "
                               f"{total} episodes) with start < stop")
        chosen.extend(range(first, stop))
    repeated = [i for i, n in Counter(chosen).items() if n > 1]
    if repeated:
        raise SafegilError(f"--episodes={text!r} selects episode {repeated[0]} more than once")
    return tuple(chosen)


@dataclass(frozen=True)
class Source:
    dataset: Path  # a dataset made by `safegil collect` (or `safegil edit`)
    episodes: tuple[int, ...] | None = None  # in this order; None = every episode

    def __post_init__(self) -> None:
        if self.episodes is not None:
            if not self.episodes:
                raise SafegilError(f"no episodes selected from {str(self.dataset)!r}")
            repeated = [i for i, n in Counter(self.episodes).items() if n > 1]
            if repeated:
                raise SafegilError(f"episode {repeated[0]} of {str(self.dataset)!r} is selected more than once")


@dataclass(frozen=True)
class EditConfig:
    operation: str  # "subset" (one source) or "merge" (two or more, their episodes one after the other)
    sources: tuple[Source, ...]
    out_dir: Path
    repo_id: str | None = None  # default: the first source's
    record: bool = True  # write the Rerun recording of the result
    overwrite: bool = False

    def __post_init__(self) -> None:
        if self.operation not in ("subset", "merge"):
            raise SafegilError(f"operation={self.operation!r} must be subset or merge")
        wanted = 1 if self.operation == "subset" else 2
        if len(self.sources) < wanted or (self.operation == "subset" and len(self.sources) > 1):
            raise SafegilError(f"{self.operation} takes {'one dataset' if wanted == 1 else 'two or more datasets'}, "
                               f"got {len(self.sources)}")
        check_not_overlapping(self.out_dir, [s.dataset for s in self.sources])
        if self.repo_id is not None:
            check_repo_id(self.repo_id)
        recorded = [self._recorded(s) for s in self.sources]
        first = recorded[0]
        for source, saved in zip(self.sources[1:], recorded[1:], strict=True):
            for key in ("system", "fps", "task"):
                if saved.get(key) != first.get(key):
                    raise SafegilError(f"cannot merge {str(source.dataset)!r} into {str(self.sources[0].dataset)!r}: "
                                       f"they differ in {key} ({_short(saved.get(key))} vs {_short(first.get(key))})")
        resolved = {str(s.dataset.resolve()) for s in self.sources}
        if len(resolved) < len(self.sources):
            raise SafegilError("merge names one dataset twice; to repeat episodes, collect more instead")

    @staticmethod
    def _recorded(source: Source) -> dict:
        info = check_dataset(source.dataset)
        saved = safegil_config(source.dataset)
        if "config" not in saved:
            raise SafegilError(f"{str(source.dataset)!r} has no safegil/config.json: edit reads datasets made by "
                               "`safegil collect` or `safegil edit`")
        total = info.get("total_episodes", 0)
        if source.episodes is not None and not all(0 <= i < total for i in source.episodes):
            raise SafegilError(f"episodes {list(source.episodes)} must lie in 0:{total} for {str(source.dataset)!r}")
        return saved

    def selections(self) -> list[tuple[int, ...]]:
        out = []
        for source in self.sources:  # every file was checked in __post_init__: the episode count is enough here
            total = json.loads((source.dataset / "meta" / "info.json").read_text())["total_episodes"]
            out.append(tuple(range(total)) if source.episodes is None else source.episodes)
        return out


def _short(value) -> str:
    text = json.dumps(value, default=str)
    return text if len(text) <= 60 else text[:57] + "..."


def run(config: EditConfig) -> Path:
    from safegil_data.collection import CollectionConfig
    from safegil_data.dataset import DatasetOutput
    from safegil_data.methods import method_info
    from safegil_data.progress import progress_bar

    saved = [safegil_config(s.dataset) for s in config.sources]
    selections = config.selections()
    methods = [s["config"]["method"] for s in saved]
    first = saved[0]
    repo_id = config.repo_id or first["repo_id"]
    # the collection whose hyperparameters the card shows: the first source's, through any earlier edits. Rebuilt
    # for its system and presets only: where its files were and which device it ran on do not matter here.
    card_config = (first.get("edit") or {}).get("card_config", first["config"])
    shown = CollectionConfig.from_recorded({**card_config, "episodes": 1, "device": "cpu", "scene": None})
    resolved, system = shown.resolved(), shown.make_system()
    with staged_output(config.out_dir, overwrite=config.overwrite, create=False,
                       inputs=[s.dataset for s in config.sources]) as root:
        rows = _episodes(config, selections, saved, methods)
        episode_methods = list(dict.fromkeys(m["safegil/method"] for _, m in rows)) \
            if "safegil/method" in rows[0][1] else methods[:1]
        origins = [{"dataset": str(s.dataset.resolve()), "repo_id": c["repo_id"], "method": m,
                    "seed": c["config"].get("seed"), "episodes": list(sel), "edit": c.get("edit")}
                   for s, c, m, sel in zip(config.sources, saved, methods, selections, strict=True)]
        edit = {"operation": config.operation, "sources": origins, "methods": episode_methods,
                "card_config": card_config}
        if config.operation == "subset" and "safegil/source_episode" not in rows[0][1]:
            # where each episode was collected, through earlier subsets (a merge stores it per episode instead)
            edit["origin"] = {"repo_id": _origin(first, selections[0][0])[0],
                              "episodes": [_origin(first, i)[1] for i in selections[0]]}
        on_policy_settings = {method_info(m).settings for m in methods} - {None}
        d_bars = {s.get("d_bar_max_fraction") for s in saved}
        recorded = {**{k: v for k, v in first.items() if k not in on_policy_settings}, "repo_id": repo_id,
                    "config": {**first["config"], "method": "+".join(episode_methods), "episodes": len(rows),
                               "seed": first["config"]["seed"] if len({o["seed"] for o in origins}) == 1 else None},
                    "d_bar_max_fraction": d_bars.pop() if len(d_bars) == 1 else None, "edit": edit}
        content = hashlib.sha256(json.dumps(edit, sort_keys=True).encode()).hexdigest()[:12]
        with DatasetOutput(root, repo_id, system, first["task"],
                           recording_id=f"{repo_id}-{content}" if config.record else None) as output:
            output.summary["edit"] = config.operation
            with progress_bar(f"edit {config.operation}", total=len(rows), unit="episodes") as advance:
                for episode, metadata in rows:
                    episode.index = output.summary["episodes"]
                    output.add(episode, metadata)
                    advance(1)
        output.finish(recorded, resolved, edit=edit)
    return config.out_dir


def _origin(saved: dict, index: int) -> tuple[str, int]:
    """(repo id, episode) where episode ``index`` of a dataset was collected, through the subsets it came from."""
    origin = (saved.get("edit") or {}).get("origin")
    return (origin["repo_id"], origin["episodes"][index]) if origin else (saved["repo_id"], index)


def _episodes(config: EditConfig, selections, saved, methods):
    """(episode, its safegil/* columns) in the output's order; a merge adds where each came from and gives every
    episode the same columns."""
    from safegil_data.dataset import OPTIONAL_EPISODE_COLUMNS, read_episodes

    merge = config.operation == "merge"
    rows, owners = [], []
    for source, selection, recorded, method in zip(config.sources, selections, saved, methods, strict=True):
        for episode, metadata in read_episodes(source.dataset, selection):
            if merge:
                repo, index = _origin(recorded, episode.index)
                origin = {"method": method, "source_repo_id": repo, "source_episode": index}
                for key in ORIGIN_COLUMNS:
                    metadata.setdefault(f"safegil/{key}", origin[key])
            rows.append((episode, metadata))
            owners.append(source.dataset)
    columns = list(dict.fromkeys(key for _, metadata in rows for key in metadata))  # as stored, then new ones
    for (_, metadata), owner in zip(rows, owners, strict=True):
        for key in columns:
            if key not in metadata:
                if key not in OPTIONAL_EPISODE_COLUMNS:
                    raise SafegilError(f"cannot merge: {str(owner)!r} has no per-episode column {key!r} that "
                                       "another source has")
                metadata[key] = OPTIONAL_EPISODE_COLUMNS[key]
    return [(episode, {key: metadata[key] for key in columns}) for episode, metadata in rows]


def _echo(path: Path) -> None:
    summary = json.loads((path / SAFEGIL_DIR / "summary.json").read_text())
    t = summary["terminations"]
    typer.echo(f"{summary['episodes']} episodes, {summary['frames']:,} frames: {t['success']} success, "
               f"{t['collision']} collision, {t['timeout']} timeout")
    typer.echo(f"wrote {path} (LeRobot v3.0); recording: {shlex.join(['safegil', 'view', str(path)])}")


cli = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
                  help="Subset or merge datasets, keeping safegil's metadata, card and recording.")
OUT = Annotated[Path, typer.Option(help="The new dataset's directory.")]
REPO_ID = Annotated[str | None, typer.Option(help="Repo id of the result (default: the first dataset's).")]
RECORD = Annotated[bool, typer.Option(help="Write the Rerun recording of the result.")]
OVERWRITE = Annotated[bool, typer.Option(help="Replace an existing output directory.")]


@cli.command("subset")
@one_line_errors
def subset_command(
    dataset: Annotated[Path, typer.Argument(help="A dataset made by `safegil collect` or `safegil edit`.")],
    episodes: Annotated[str, typer.Option(help="Indices and half-open ranges, in the order wanted: 0:40 or 0,3,7.")],
    out: OUT, repo_id: REPO_ID = None, record: RECORD = True, overwrite: OVERWRITE = False,
) -> None:
    """Keep the chosen episodes of a dataset (renumbered from 0), with their scenes, seeds and metadata."""
    info = check_dataset(dataset)
    chosen = episode_selection(episodes, info.get("total_episodes", 0))
    _echo(run(EditConfig("subset", (Source(dataset, chosen),), out, repo_id=repo_id, record=record,
                         overwrite=overwrite)))


@cli.command("merge")
@one_line_errors
def merge_command(
    datasets: Annotated[list[Path], typer.Argument(help="Two or more datasets of one system, merged in this order.")],
    out: OUT, repo_id: REPO_ID = None, record: RECORD = True, overwrite: OVERWRITE = False,
) -> None:
    """One dataset of every episode of the given ones, each keeping the method and dataset it came from."""
    _echo(run(EditConfig("merge", tuple(Source(d) for d in datasets), out, repo_id=repo_id, record=record,
                         overwrite=overwrite)))
