"""Stage `train`: the MLP policy from a dataset, one run per seed: behavior cloning through lerobot's own training
loop (the default), or GAIL (PPO on a discriminator's reward in the system's world, torchrl's losses)."""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import typer

from pipelines._cli import check_replay_alone, int_list, one_line_errors, recorded_config
from safegil_data.dataset_files import check_dataset, safegil_config
from safegil_data.distributed import ClusterConfig
from safegil_data.errors import SafegilError, check_device
from safegil_data.gail.config import GailConfig
from safegil_data.mlp import ACTIVATIONS
from safegil_data.outputs import check_not_overlapping, staged_output, to_jsonable, write_json
from safegil_data.patching import torch_threads
from safegil_data.provenance import PROVENANCE, data_provenance

CHECKPOINT = Path("checkpoints") / "last" / "pretrained_model"
REPLAY_OPTIONS = {"out", "config", "overwrite", "workers", "ray_address"}  # beside --config: they shape no weight


@dataclass(frozen=True)
class TrainConfig:
    dataset: Path  # a dataset made by `safegil collect`
    out_dir: Path  # one lerobot run per seed under out_dir/seed_<s>
    seeds: tuple[int, ...] = (0,)
    steps: int = 3000  # optimizer steps
    batch_size: int = 256
    lr: float = 1e-3
    hidden_dims: tuple[int, ...] = (64, 64, 64)
    activation: str = "tanh"
    device: str = "cpu"
    log_freq: int = 500
    num_workers: int = 0  # lerobot data-loader workers (default path only); each costs seconds to start
    fast_data: bool = True  # state-only datasets: frames in memory, a batch is one indexing operation
    # torch's CPU threads while a seed trains; None: the method's own (Trainer.threads). At large batches the count
    # also changes the order of sums, so it is recorded
    threads: int | None = None
    episodes: int | None = None  # train on the dataset's first N demonstrations; None = all of them
    method: str = "bc"  # a key of TRAINERS
    gail: GailConfig = field(default_factory=GailConfig)  # method gail only
    cluster: ClusterConfig = ClusterConfig()  # --workers / --ray-address: one Ray task per seed
    overwrite: bool = False
    extra: dict = field(default_factory=dict)  # more SafegilMLPConfig fields

    def __post_init__(self) -> None:
        # resolved: the checkpoint records where its data is, whatever the caller's working directory
        object.__setattr__(self, "dataset", Path(self.dataset).resolve())
        object.__setattr__(self, "out_dir", Path(self.out_dir))
        check_not_overlapping(self.out_dir, [self.dataset])
        info = check_dataset(self.dataset)
        safegil_config(self.dataset)  # valid JSON where present
        total = info.get("total_episodes")
        if self.episodes is not None and not 1 <= self.episodes <= (total or self.episodes):
            raise SafegilError(f"episodes={self.episodes} must be in [1, {total}] (the dataset's demonstrations)")
        if not self.seeds:
            raise SafegilError("give at least one seed")
        if self.steps < 1 or self.batch_size < 1:
            raise SafegilError(f"steps={self.steps} and batch_size={self.batch_size} must be >= 1")
        if not self.lr > 0:
            raise SafegilError(f"lr={self.lr} must be > 0")
        if not self.hidden_dims or min(self.hidden_dims) < 1:
            raise SafegilError(f"hidden={','.join(map(str, self.hidden_dims))} must be one or more layer sizes >= 1")
        if self.activation not in ACTIVATIONS:
            raise SafegilError(f"activation={self.activation!r} must be one of {', '.join(ACTIVATIONS)}")
        if any(s < 0 for s in self.seeds) or len(set(self.seeds)) != len(self.seeds):
            raise SafegilError(f"seeds={','.join(map(str, self.seeds))} must be distinct integers >= 0")
        if self.num_workers < 0:
            raise SafegilError(f"num_workers={self.num_workers} must be >= 0")
        if self.threads is not None and self.threads < 1:
            raise SafegilError(f"threads={self.threads} must be >= 1")
        if self.method not in TRAINERS:
            raise SafegilError(f"method={self.method!r} must be one of {', '.join(TRAINERS)}")
        object.__setattr__(self, "device", check_device(self.device))  # the resolved name is recorded
        if self.threads is None:
            object.__setattr__(self, "threads", TRAINERS[self.method].threads)
        if TRAINERS[self.method].cpu_only and self.device != "cpu":
            raise SafegilError(f"--method {self.method} trains on the CPU (its world runs there); device "
                               f"{self.device!r} is not supported, pass --device cpu")


def from_recorded(recorded: dict, **options) -> TrainConfig:
    """The TrainConfig a ``train.json`` records, with ``options`` (out_dir, overwrite, cluster) in place of its
    own: the same seeds, steps and data, so the same weights."""
    fields = {**recorded, **options}
    try:
        fields["seeds"] = tuple(fields["seeds"])
        fields["hidden_dims"] = tuple(fields["hidden_dims"])
        gail = dict(fields.get("gail") or {})
        for key in ("discriminator_hidden", "critic_hidden"):
            if key in gail:
                gail[key] = tuple(gail[key])
        fields["gail"] = GailConfig(**gail)
        return TrainConfig(**fields)
    except (KeyError, TypeError) as err:
        raise SafegilError(f"the recorded training does not match this version's settings ({err})") from None


def dataset_identity(dataset: Path) -> tuple[str, str]:
    """(repo_id, system) of a dataset, from its safegil config or, for other LeRobot datasets, its info."""
    data = safegil_config(dataset)
    if "config" in data:
        return data.get("repo_id", "local/data"), data["config"]["system"]
    return "local/data", check_dataset(dataset).get("robot_type") or ""


def _policy_config(config: TrainConfig, system: str):
    from policies.configuration_safegil_mlp import SafegilMLPConfig

    return SafegilMLPConfig(device=config.device, push_to_hub=False, hidden_dims=list(config.hidden_dims),
                            activation=config.activation, optimizer_lr=config.lr, system=system, **config.extra)


def _provenance(config: TrainConfig, seed: int, **extra) -> dict:
    provenance = data_provenance(config.dataset)
    if config.episodes is not None:  # the first N of the dataset's demonstrations
        provenance["demonstrations"] = config.episodes
    return {**provenance, **extra, "train_seed": seed}


def train_one(config: TrainConfig, seed: int, output_dir: Path) -> Path:
    """lerobot's `train` with the safegil_mlp plugin; returns the final pretrained_model directory."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from lerobot.configs.default import DatasetConfig
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.scripts.lerobot_train import train

    import policies  # noqa: F401  (registers the plugin)
    from safegil_data.training import lerobot_training_data, one_line_config_log

    repo_id, system = dataset_identity(config.dataset)
    policy = _policy_config(config, system)
    with lerobot_training_data(fast=config.fast_data), one_line_config_log():
        train(TrainPipelineConfig(
            dataset=DatasetConfig(repo_id=repo_id, root=str(config.dataset),
                                  episodes=None if config.episodes is None else list(range(config.episodes))),
            policy=policy,
            output_dir=output_dir, steps=config.steps, batch_size=config.batch_size, num_workers=config.num_workers,
            log_freq=config.log_freq, save_freq=config.steps, seed=seed))
    write_json(output_dir / CHECKPOINT / PROVENANCE, _provenance(config, seed))
    return output_dir / CHECKPOINT


def train_gail_one(config: TrainConfig, seed: int, output_dir: Path) -> Path:
    """GAIL from the dataset's demonstrations; the checkpoint is lerobot's layout, the same policy and processors
    as behavior cloning writes (so eval and lerobot-eval load it alike), with gail.json beside it."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from lerobot.common.train_utils import get_step_checkpoint_dir, save_checkpoint, update_last_checkpoint
    from lerobot.configs.default import DatasetConfig
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.datasets import LeRobotDataset
    from lerobot.policies import make_policy, make_pre_post_processors
    from lerobot.utils.random_utils import set_seed

    import policies  # noqa: F401  (registers the plugin)
    from safegil_data.gail.trainer import train_gail
    from safegil_data.progress import progress_bar
    from safegil_data.registry import make_track_aware_system
    from safegil_data.training import InMemoryFrames

    repo_id, system_name = dataset_identity(config.dataset)
    track = safegil_config(config.dataset).get("config", {}).get("track")  # a track-bound system's: the data's own
    system = make_track_aware_system(system_name, track=track)
    episodes = None if config.episodes is None else list(range(config.episodes))
    cfg = TrainPipelineConfig(dataset=DatasetConfig(repo_id=repo_id, root=str(config.dataset), episodes=episodes),
                              policy=_policy_config(config, system_name), output_dir=output_dir,
                              steps=config.gail.iterations, batch_size=config.gail.minibatch, seed=seed)
    cfg.validate()
    dataset = LeRobotDataset(repo_id, root=config.dataset, episodes=episodes)
    set_seed(seed)  # the policy's initial weights come from the seed, as in lerobot's own train()
    policy = make_policy(cfg.policy, ds_meta=dataset.meta)
    pre, post = make_pre_post_processors(cfg.policy, dataset_stats=dataset.meta.stats)
    frames = InMemoryFrames(dataset).columns
    expert = pre({"observation.state": frames["observation.state"], "action": frames["action"]})

    def normalize(obs):
        return pre({"observation.state": obs.float()})["observation.state"]

    with progress_bar(f"gail {system_name} seed {seed}", config.gail.iterations, "PPO iterations") as advance:
        result = train_gail(system, policy.net, expert["observation.state"], expert["action"], normalize, post,
                            config.gail, seed, on_iteration=lambda entry: advance(1))
    checkpoint_dir = get_step_checkpoint_dir(output_dir, cfg.steps, cfg.steps)
    save_checkpoint(checkpoint_dir, cfg.steps, cfg, policy.eval(), result.optimizer, None, pre, post)
    update_last_checkpoint(checkpoint_dir)
    write_json(output_dir / "gail.json", {"env_steps": result.env_steps, "seconds": result.seconds,
                                          "reward_before": result.reward_before, "reward_after": result.reward_after,
                                          "iterations": result.iterations})
    provenance = _provenance(config, seed)
    write_json(output_dir / CHECKPOINT / PROVENANCE,
               {**provenance, "data_method": provenance["method"], "method": "gail", "env_steps": result.env_steps})
    return output_dir / CHECKPOINT


@dataclass(frozen=True)
class Trainer:
    """How ``--method`` trains a seed's policy from the data."""

    train: Callable[[TrainConfig, int, Path], Path]
    gail_settings: bool = False  # takes --env-steps, --gail-envs, --gail-bc-steps
    cpu_only: bool = False  # its world and losses run on the CPU
    # torch's CPU threads by default (None: the process's). Behavior cloning: one, since the policy's layers are
    # too small to split across cores (docs/benchmarks.md). GAIL keeps the process's: its world's simulator pool
    # sizes itself from torch's thread count, and physics is most of its time
    threads: int | None = None


TRAINERS = {"bc": Trainer(train_one, threads=1),
            "gail": Trainer(train_gail_one, gail_settings=True, cpu_only=True)}


def train_seed(config: TrainConfig, seed: int, output_dir: Path) -> None:
    """One seed's policy by ``config.method``, with torch on ``config.threads`` threads (None: the process's)."""
    with contextlib.nullcontext() if config.threads is None else torch_threads(config.threads):
        TRAINERS[config.method].train(config, seed, output_dir)


def trained_files(config: TrainConfig, seed: int) -> tuple[dict[str, bytes | str], float]:
    """One seed trained in a scratch directory (on a Ray worker): its files (a symlink as its target, a str) by
    relative path, and the wall time."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="safegil-train-") as scratch:
        out = Path(scratch) / f"seed_{seed}"
        start = time.perf_counter()
        train_seed(config, seed, out)
        seconds = time.perf_counter() - start
        files: dict[str, bytes | str] = {}
        for folder, dirs, names in os.walk(out):  # does not descend into symlinked directories (checkpoints/last)
            for name in dirs + names:
                path = Path(folder) / name
                if path.is_symlink():
                    files[str(path.relative_to(out))] = os.readlink(path)
                elif path.is_file():
                    files[str(path.relative_to(out))] = path.read_bytes()
        return files, seconds


def _place(files: dict[str, bytes | str], root: Path) -> None:
    for relative, content in files.items():
        path = root / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, str):
            path.symlink_to(content)
        else:
            path.write_bytes(content)


def _record_final_place(run_dir: Path, final: Path) -> None:
    """lerobot's train_config.json names the directory it trained in (a staging area or a worker's scratch
    directory); it names the place the run ends up in instead."""
    for config_file in run_dir.glob("checkpoints/[0-9]*/pretrained_model/train_config.json"):
        text = config_file.read_text()
        recorded = json.loads(text).get("output_dir")
        if recorded is not None:
            config_file.write_text(text.replace(f'"output_dir": {json.dumps(recorded)}',
                                                f'"output_dir": {json.dumps(str(final))}', 1))


def run(config: TrainConfig) -> Path:
    timings = {}
    with staged_output(config.out_dir, overwrite=config.overwrite, inputs=[config.dataset]) as stage:
        if config.cluster.enabled:
            from safegil_data.distributed import map_on_cluster

            def place(i: int, result) -> None:
                files, seconds = result
                _place(files, stage / f"seed_{config.seeds[i]}")
                timings[f"seed_{config.seeds[i]}"] = seconds

            map_on_cluster(config.cluster, trained_files, [(config, seed) for seed in config.seeds], on_result=place)
        else:
            for seed in config.seeds:
                start = time.perf_counter()
                train_seed(config, seed, stage / f"seed_{seed}")
                timings[f"seed_{seed}"] = time.perf_counter() - start
        for seed in config.seeds:
            _record_final_place(stage / f"seed_{seed}", config.out_dir.resolve() / f"seed_{seed}")
        write_json(stage / "train.json", {"config": to_jsonable(config), "system": dataset_identity(config.dataset)[1],
                                          "checkpoints": {f"seed_{s}": str(Path(f"seed_{s}") / CHECKPOINT)
                                                          for s in config.seeds},
                                          "seconds": timings})
    return config.out_dir


def checkpoints(train_dir: Path) -> list[Path]:
    """The final pretrained_model of every seed of a `safegil train` output (or the path itself)."""
    if (train_dir / "config.json").is_file() and (train_dir / "model.safetensors").is_file():
        return [train_dir]
    if (train_dir / CHECKPOINT).is_dir():  # one seed's lerobot run
        return [train_dir / CHECKPOINT]
    found = sorted(train_dir.glob(f"seed_*/{CHECKPOINT}"))
    if not found:
        raise SafegilError(f"no checkpoint in {str(train_dir)!r}: expected a pretrained_model directory or the "
                           "output of `safegil train`")
    return found


@one_line_errors
def train_command(
    out: Annotated[Path, typer.Option("--out", help="Output directory: seed_<s>/ lerobot runs and train.json.")],
    dataset: Annotated[Path | None, typer.Option(help="Dataset made by `safegil collect`.", show_default=False)
                       ] = None,
    config: Annotated[Path | None, typer.Option(help="Run again the training a train.json (or the directory "
                                                     "holding it) records: the same weights.",
                                                show_default=False)] = None,
    seed: Annotated[int, typer.Option(help="Training seed.")] = 0,
    seeds: Annotated[str | None, typer.Option(help="Comma-separated seeds (overrides --seed), e.g. 0,1,2.")] = None,
    steps: Annotated[int, typer.Option(help="Optimizer steps (behavior cloning).")] = 3000,
    batch_size: Annotated[int, typer.Option(help="Batch size (frames).")] = 256,
    lr: Annotated[float, typer.Option(help="Adam learning rate.")] = 1e-3,
    hidden: Annotated[str, typer.Option(help="Hidden layer sizes, comma-separated.")] = "64,64,64",
    activation: Annotated[str, typer.Option(help="tanh, relu, gelu or elu.")] = "tanh",
    device: Annotated[str, typer.Option(help="auto, cpu or cuda (auto: cuda when torch sees a GPU).")] = "cpu",
    fast_data: Annotated[bool, typer.Option(help="State-only datasets: batches from frames in memory (the same "
                                                 "batches as lerobot's per-item loading, much faster).")] = True,
    num_workers: Annotated[int, typer.Option(help="Data-loader worker processes (0 = in the main process).")] = 0,
    threads: Annotated[int | None, typer.Option(help="Torch CPU threads while a seed trains (default: 1 for bc, "
                                                     "whose layers are too small to split across cores; the "
                                                     "process's for gail).", show_default=False)] = None,
    episodes: Annotated[int | None, typer.Option(help="Train on the dataset's first N demonstrations (default: "
                                                      "all).", show_default=False)] = None,
    method: Annotated[str, typer.Option(help="bc (behavior cloning, lerobot's loop) or gail (PPO on a "
                                             "discriminator's reward in the system's world).")] = "bc",
    env_steps: Annotated[int | None, typer.Option(help=f"GAIL: policy transitions in the world, in all (default: "
                                                       f"{GailConfig.env_steps:,}).", show_default=False)] = None,
    gail_envs: Annotated[int | None, typer.Option(help=f"GAIL: episodes simulated side by side (default: "
                                                       f"{GailConfig.num_envs}).", show_default=False)] = None,
    gail_bc_steps: Annotated[int | None, typer.Option(help="GAIL: behavior-cloning steps that warm-start the policy "
                                                           "(default: 0, plain GAIL).", show_default=False)] = None,
    workers: Annotated[int, typer.Option(help="Train the seeds on a local Ray cluster of this many workers (started "
                                              "and stopped here); 0 = one process.")] = 0,
    ray_address: Annotated[str | None, typer.Option(help="Use an existing Ray cluster instead: auto or host:port.")
                           ] = None,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing output directory.")] = False,
) -> None:
    """The MLP policy from a dataset: behavior cloning with lerobot's training loop, or GAIL (--method gail).

    Behavior cloning fits the expert's labels through lerobot's own loop (the safegil_mlp plugin); GAIL trains the
    same network by PPO on a discriminator's reward in the system's world."""
    cluster = ClusterConfig(workers=workers, address=ray_address)
    if config is not None:
        check_replay_alone(train_command, locals(), REPLAY_OPTIONS)
        path = run(from_recorded(recorded_config(config, "train.json", "train"), out_dir=out, overwrite=overwrite,
                                 cluster=cluster))
        for ckpt in checkpoints(path):
            typer.echo(f"checkpoint: {ckpt}")
        return
    if dataset is None:
        raise SafegilError("give --dataset (or --config FILE to run a recorded training again)")
    seed_list = int_list("--seeds", seeds) if seeds else (seed,)
    dims = int_list("--hidden", hidden)
    gail_flags = {"num_envs": gail_envs, "env_steps": env_steps, "bc_steps": gail_bc_steps}
    given = {key: value for key, value in gail_flags.items() if value is not None}
    if given and method in TRAINERS and not TRAINERS[method].gail_settings:
        raise SafegilError(f"--env-steps, --gail-envs and --gail-bc-steps set GAIL's training; --method {method} "
                           "takes none of them")
    path = run(TrainConfig(dataset=dataset, out_dir=out, seeds=seed_list, steps=steps, batch_size=batch_size,
                           lr=lr, hidden_dims=dims, activation=activation, device=device, num_workers=num_workers,
                           threads=threads, fast_data=fast_data, episodes=episodes, method=method, overwrite=overwrite,
                           gail=GailConfig(**given), cluster=cluster))
    for ckpt in checkpoints(path):
        typer.echo(f"checkpoint: {ckpt}")
