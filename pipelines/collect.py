"""Stage `collect`: guided (MPC-SafeGIL) or baseline demonstrations as a LeRobot v3.0 dataset, with a recording."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from pipelines._cli import check_replay_alone, int_list, one_line_errors
from safegil_data.collection import CollectionConfig, Episode, collect, method_names
from safegil_data.dagger import DaggerConfig
from safegil_data.dart import DartConfig
from safegil_data.dataset import DatasetOutput, DatasetWriter
from safegil_data.dataset_files import SAFEGIL_DIR
from safegil_data.distributed import ClusterConfig, collect_on_cluster
from safegil_data.errors import SafegilError, check_repo_id
from safegil_data.journal import EpisodeJournal
from safegil_data.methods import method_info
from safegil_data.outputs import JOURNAL, check_not_overlapping, locked_area, staged_output, write_json
from safegil_data.progress import collection_progress
from safegil_data.registry import system_names
from safegil_data.systems.task import TaskSystem

REPLAY_OPTIONS = {"out", "config", "record", "overwrite", "resume", "workers", "ray_address"}  # beside --config


@dataclass(frozen=True)
class CollectConfig:
    out_dir: Path  # the dataset root
    collection: CollectionConfig
    repo_id: str | None = None  # default local/<system>_<method>
    record: bool = True  # write the Rerun recording
    fast_write: bool = True  # skip lerobot's image-embedding pass (state-only data; same files)
    overwrite: bool = False
    dagger: DaggerConfig = DaggerConfig()  # rounds, mixing and learner training of --method dagger
    dart: DartConfig = DartConfig()  # rounds, alpha and learner training of --method dart
    resume: bool = False  # continue from the finished episodes a killed run of the same command left
    cluster: ClusterConfig = ClusterConfig()  # --workers / --ray-address: waves of episodes as Ray tasks

    def __post_init__(self) -> None:
        check_not_overlapping(self.out_dir, [self.collection.scene, self.collection.track])
        if self.repo_id is not None:
            check_repo_id(self.repo_id)
        if self.resume and method_info(self.collection.method).on_policy:
            raise SafegilError(f"--resume continues off-policy collections; method {self.collection.method!r} trains "
                               "a learner between rounds and restarts from round 0")
        if self.cluster.enabled and method_info(self.collection.method).on_policy:
            raise SafegilError(f"--workers / --ray-address spread off-policy collections; method "
                               f"{self.collection.method!r} runs its rounds in one process")

    @property
    def rounds_settings(self):
        """The settings of an on-policy method (the field its registration names), None for the others."""
        name = method_info(self.collection.method).settings
        return getattr(self, name) if name else None

    @property
    def resolved_repo_id(self) -> str:
        return self.repo_id or f"local/{self.collection.system}_{self.collection.method.replace('-', '_')}"


def run(config: CollectConfig) -> Path:
    resolved = config.collection.resolved()
    system: TaskSystem = config.collection.make_system()
    on_policy = method_info(config.collection.method).on_policy
    with staged_output(config.out_dir, overwrite=config.overwrite, create=False,
                       inputs=[config.collection.scene, config.collection.track],
                       resume=None if on_policy else config.resume) as root:
        journal = None if on_policy else EpisodeJournal(root.parent / JOURNAL, _journal_key(config, resolved))
        with DatasetOutput(root, config.resolved_repo_id, system, resolved.task, fast=config.fast_write,
                           recording_id=recording_id(config, resolved) if config.record else None) as output:
            summary = output.summary

            def on_episode(episode: Episode) -> None:
                if journal is not None:
                    journal.add(episode)  # first: once journaled, a kill -9 cannot lose it
                output.add(episode)

            label = f"collect {config.collection.system} / {config.collection.method}"
            if config.cluster.enabled:
                label += f" on Ray ({config.cluster.address or f'{config.cluster.workers} local workers'})"
            total = config.collection.episodes * (config.rounds_settings.rounds if on_policy else 1)
            with collection_progress(label, total) as counts:
                if on_policy:  # written once all rounds are in: the aggregate is the dataset
                    episodes, summary["rounds"] = _collect_rounds(config, system, resolved.task, counts)
                    for episode in episodes:
                        on_episode(episode)
                else:
                    done = journal.finished()  # a resumed run's episodes 0..k-1, replayed in order
                    if done:
                        summary["resumed_from_episodes"] = len(done)
                    for episode in done:
                        on_episode(episode)
                        counts.step(episode.length)
                        counts.finish(episode.termination)
                    if config.cluster.enabled:
                        summary["cluster"] = config.cluster.to_dict()  # not in config.json: it shapes no file
                        collect_on_cluster(config.collection, config.cluster, start=len(done), on_episode=on_episode,
                                           on_step=counts.step, on_finish=counts.finish, on_workers=counts.alive)
                    else:
                        collect(config.collection, on_episode=on_episode, on_step=counts.step,
                                on_finish=counts.finish, start=len(done))
        extra = {method_info(config.collection.method).settings: dataclasses.asdict(config.rounds_settings)} \
            if on_policy else {}
        output.finish({**resolved.to_dict(), "repo_id": config.resolved_repo_id, "system": system.describe(),
                       "fps": output.writer.fps, **extra}, resolved)
    return config.out_dir


def _journal_key(config: CollectConfig, resolved) -> dict:
    """What must match for a resumed run to continue a killed one: everything that shapes the files."""
    return json.loads(json.dumps({**resolved.to_dict(), "repo_id": config.resolved_repo_id, "record": config.record,
                                  "fast_write": config.fast_write}, default=str))


def recording_id(config: CollectConfig, resolved) -> str:
    """Unique per dataset, stable per content: the repo id (shared by every seed) plus a hash of what was collected,
    so two recordings opened side by side in Rerun do not merge."""
    content = json.dumps({**resolved.to_dict(), "repo_id": config.resolved_repo_id,
                          "rounds": dataclasses.asdict(config.rounds_settings) if config.rounds_settings else None},
                         sort_keys=True, default=str)
    return f"{config.resolved_repo_id}-{hashlib.sha256(content.encode()).hexdigest()[:12]}"


def _collect_rounds(config: CollectConfig, system: TaskSystem, task: str, counts) -> tuple[list[Episode], list]:
    """The rounds of an on-policy method (DAgger, DART); each intermediate learner is trained by lerobot on the
    aggregate so far, in a locked scratch directory beside the output that is removed afterwards."""
    info = method_info(config.collection.method)
    settings = config.rounds_settings
    from pipelines.train import TrainConfig, checkpoints
    from pipelines.train import run as train_run
    from safegil_data.evaluation import PolicyController

    sizes: list[dict] = []

    def train(aggregate: list[Episode], round_index: int):
        data = scratch / f"round_{round_index}" / "data"
        with DatasetWriter(data, config.resolved_repo_id, system, task, fast=True) as writer:
            for episode in aggregate:
                writer.add(episode)
        (data / SAFEGIL_DIR).mkdir(exist_ok=True)
        write_json(data / SAFEGIL_DIR / "config.json", {"repo_id": config.resolved_repo_id,
                                                        "config": {"system": system.name, "method": info.name}})
        out = train_run(TrainConfig(dataset=data, out_dir=scratch / f"round_{round_index}" / "train",
                                    seeds=(settings.train_seed,), steps=settings.train_steps,
                                    hidden_dims=settings.hidden_dims))
        return PolicyController(checkpoints(out)[0], system, config.collection.device)

    def on_round(round_index: int, aggregate: list[Episode]) -> None:
        sizes.append({"round": round_index, "episodes": len(aggregate),
                      "frames": int(sum(e.length for e in aggregate))})

    with locked_area(config.out_dir, "rounds") as scratch:
        episodes = info.run_rounds(config.collection, settings, train, on_round=on_round, on_step=counts.step,
                                   on_finish=counts.finish)
    return episodes, sizes


@one_line_errors
def collect_command(
    out: Annotated[Path, typer.Option("--out", help="Dataset root to create (LeRobot v3.0).")],
    system: Annotated[str | None, typer.Option(help=f"System: {', '.join(system_names(tasks_only=True))}.",
                                               show_default=False)] = None,
    method: Annotated[str | None, typer.Option(help=f"Method: {', '.join(method_names())}.", show_default=False)
                      ] = None,
    episodes: Annotated[int | None, typer.Option(help="Number of demonstrations (DAgger: per round).",
                                                 show_default=False)] = None,
    config: Annotated[Path | None, typer.Option("--config", help="Run again the collection a dataset's "
                                                "safegil/config.json records (instead of --system, --method, "
                                                "--episodes and the settings): the same files.",
                                                show_default=False)] = None,
    seed: Annotated[int, typer.Option(help="Collection seed; each episode gets its own spawned seed.")] = 0,
    scene: Annotated[Path | None, typer.Option(help="Scene JSON fixing every episode's scene; default: sampled.")
                     ] = None,
    track: Annotated[Path | None, typer.Option(help="racecar: F1TENTH centerline CSV; default: the shipped "
                                                     "training track.")] = None,
    rounds: Annotated[int, typer.Option(help="DAgger, DART: rounds, round 0 being the expert's demonstrations.")
                      ] = 4,
    beta: Annotated[float, typer.Option(help="DAgger: round r executes the expert's action with probability "
                                             "beta**r.")] = 0.5,
    alpha: Annotated[float | None, typer.Option(help="DART: rescale the estimated noise to this expected error "
                                                     "(DART's alpha); default: as estimated.")] = None,
    dagger_steps: Annotated[int, typer.Option("--dagger-steps", "--learner-steps",
                                              help="DAgger, DART: lerobot steps per intermediate learner.")] = 1000,
    dagger_hidden: Annotated[str, typer.Option("--dagger-hidden", "--learner-hidden",
                                               help="DAgger, DART: hidden sizes of the intermediate learners.")
                             ] = "64,64,64",
    d_bar_max: Annotated[float | None, typer.Option(help="d_bar_max as a fraction of u_bar; default: the preset.")
                         ] = None,
    samples: Annotated[int | None, typer.Option("--samples", "-N", help="Adversary samples; default: preset.")
                       ] = None,
    horizon: Annotated[int | None, typer.Option("--horizon", "-H", help="Adversary horizon, steps; default: preset.")
                       ] = None,
    top_k: Annotated[int | None, typer.Option("--top-k", "-K", help="Adversary top K; default: preset.")] = None,
    temperature: Annotated[float | None, typer.Option(help="Adversary lambda (m); default: preset.")] = None,
    max_steps: Annotated[int | None, typer.Option(help="Episode timeout in steps; default: preset.")] = None,
    batch_size: Annotated[int, typer.Option(help="Episodes simulated side by side.")] = 128,
    device: Annotated[str, typer.Option(help="auto, cpu or cuda (auto: cuda when torch sees a GPU).")] = "cpu",
    compile: Annotated[bool, typer.Option(help="torch.compile the adversary's rollout (~40 s once).")] = False,
    adversary_dynamics: Annotated[str | None, typer.Option(
        help="What the adversary's samples roll out: model (the system's own model) or a simulator the system "
             "offers (quadrotor: mujoco, the 6-DoF MuJoCo quadrotor; quadruped: mujoco, the robot, by default, "
             "or unicycle). Default: the system's own.", show_default=False)] = None,
    dynamics: Annotated[str | None, typer.Option(
        help="What the episodes run in: model, or a simulator the system offers (the same names as "
             "--adversary-dynamics); the expert keeps planning on its model. Default: the system's own.",
        show_default=False)] = None,
    record: Annotated[bool, typer.Option(help="Write the Rerun recording (safegil/recording.rrd).")] = True,
    repo_id: Annotated[str | None, typer.Option(help="Dataset repo id; default local/<system>_<method>.")] = None,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing dataset directory.")] = False,
    resume: Annotated[bool, typer.Option(help="Continue from the finished episodes a killed run of this command "
                                              "left in its staging area (the result is the same dataset).")
                      ] = False,
    workers: Annotated[int, typer.Option(help="Spread waves of --batch-size episodes over a local Ray cluster of "
                                              "this many workers (started and stopped here); 0 = one process.")
                       ] = 0,
    ray_address: Annotated[str | None, typer.Option(help="Use an existing Ray cluster instead: auto or host:port.")
                           ] = None,
) -> None:
    """Collect demonstrations (paper Algorithm 1) into a LeRobot dataset: the expert's label is `action`."""
    if config is not None:
        check_replay_alone(collect_command, locals(), REPLAY_OPTIONS)
        path = run(replayed(config, out, record=record, overwrite=overwrite, resume=resume,
                            cluster=ClusterConfig(workers=workers, address=ray_address)))
        _echo_summary(path)
        return
    missing = [flag for flag, value in (("--system", system), ("--method", method), ("--episodes", episodes))
               if value is None]
    if missing:
        raise SafegilError(f"give {', '.join(missing)} (or --config FILE to run a recorded collection again)")
    collection = CollectionConfig(system=system, method=method, episodes=episodes, seed=seed, scene=scene,
                                  track=track, d_bar_max_fraction=d_bar_max, max_steps=max_steps,
                                  batch_size=batch_size, device=device, compile=compile,
                                  adversary_dynamics=adversary_dynamics, dynamics=dynamics)
    hidden = int_list("--dagger-hidden", dagger_hidden)
    dagger = DaggerConfig(rounds=rounds, beta=beta, train_steps=dagger_steps, hidden_dims=hidden)
    dart = DartConfig(rounds=rounds, alpha=alpha, train_steps=dagger_steps, hidden_dims=hidden)
    overrides = {k: v for k, v in (("num_samples", samples), ("horizon", horizon), ("top_k", top_k),
                                   ("temperature", temperature)) if v is not None}
    collection = collection.with_adversary(**overrides)
    path = run(CollectConfig(out_dir=out, collection=collection, repo_id=repo_id, record=record,
                             overwrite=overwrite, dagger=dagger, dart=dart, resume=resume,
                             cluster=ClusterConfig(workers=workers, address=ray_address)))
    _echo_summary(path)


def replayed(path: Path, out: Path, **options) -> CollectConfig:
    """The CollectConfig a dataset's ``safegil/config.json`` (or the dataset root holding it) records, writing to
    ``out``; ``options``: record, overwrite, resume, cluster (they shape no file but the recording)."""
    path = Path(path)
    if path.is_dir():
        path = path / SAFEGIL_DIR / "config.json"
    try:
        recorded = json.loads(path.read_text())
    except FileNotFoundError:
        raise SafegilError(f"--config {str(path)!r} does not exist") from None
    except (ValueError, UnicodeDecodeError) as err:
        raise SafegilError(f"--config {str(path)!r} is not a config.json written by `safegil collect` "
                           f"({err!r})") from None
    if isinstance(recorded, dict) and isinstance(recorded.get("edit"), dict):
        raise SafegilError(f"--config {str(path)!r} was written by `safegil edit {recorded['edit'].get('operation')}`: "
                           "replay each source's own config.json, then edit again")
    try:
        collection = CollectionConfig.from_recorded(recorded["config"])
        settings = {}
        for key, cls in (("dagger", DaggerConfig), ("dart", DartConfig)):
            if key in recorded:
                settings[key] = cls(**{**recorded[key], "hidden_dims": tuple(recorded[key]["hidden_dims"])})
    except (ValueError, KeyError, TypeError, AttributeError) as err:
        raise SafegilError(f"--config {str(path)!r} is not a config.json written by `safegil collect` "
                           f"({err!r})") from None
    return CollectConfig(out_dir=out, collection=collection, repo_id=recorded.get("repo_id"), **settings, **options)


def _echo_summary(path: Path) -> None:
    summary = json.loads((path / SAFEGIL_DIR / "summary.json").read_text())
    t = summary["terminations"]
    typer.echo(f"{summary['episodes']} episodes, {summary['frames']:,} frames in {summary['seconds']:.1f} s "
               f"({summary['frames_per_s']:,.0f} frames/s): {t['success']} success, {t['collision']} collision, "
               f"{t['timeout']} timeout")
    typer.echo(f"wrote {path} (LeRobot v3.0); recording: {shlex.join(['safegil', 'view', str(path)])}")

