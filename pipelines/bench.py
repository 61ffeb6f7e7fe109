"""Stage `bench`: throughput of the batched MPPI adversary against pytorch_mppi on the same Dubins problem."""

from __future__ import annotations

import json
import shutil
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
import typer

from pipelines._cli import int_list, one_line_errors
from safegil_data.errors import SafegilError
from safegil_data.mppi import MPPIAdversary, MPPIConfig
from safegil_data.outputs import staged_output, to_jsonable, write_json
from safegil_data.progress import progress_bar
from safegil_data.registry import make_system
from safegil_data.scenes import SceneBatch, load_scene

VARIANTS = ("eager", "compiled", "step-loop")


def step_loop_model(system):
    """The same system without its closed-form ``min_margin_along``: the generic per-step loop of ``System``."""
    from safegil_data.systems.base import System

    return type(f"{type(system).__name__}StepLoop", (type(system),), {"min_margin_along": System.min_margin_along})()


@dataclass(frozen=True)
class BenchConfig:
    out_dir: Path
    batches: tuple[int, ...] = (1, 64, 1024)  # states solved per call
    num_samples: int = 1000  # N
    horizon: int = 20  # H steps
    top_k: int = 10  # K
    d_bar: float = 0.5  # rad/s
    min_time_s: float = 1.0  # each measurement repeats until it has run this long (at least twice)
    peer: bool = True  # also time pytorch_mppi
    variants: tuple[str, ...] = ("eager", "compiled", "step-loop")  # closed form without / with torch.compile;
    # step-loop: the generic System.min_margin_along loop of the same model, as a model without a closed form runs
    mujoco_batches: tuple[int, ...] = (1, 16)  # states per call through the 6-DoF MuJoCo quadrotor; () = none
    devices: tuple[str, ...] = ()  # empty = cpu, plus cuda when available
    seed: int = 0
    overwrite: bool = False

    def __post_init__(self) -> None:
        if not self.batches or min(self.batches) < 1:
            raise SafegilError(f"batches={self.batches} must be one or more sizes >= 1")
        if not self.min_time_s > 0:
            raise SafegilError(f"min_time={self.min_time_s} must be > 0 seconds")
        if not self.variants or set(self.variants) - set(VARIANTS):
            raise SafegilError(f"variants={self.variants} must be among {', '.join(VARIANTS)}")
        if self.mujoco_batches and min(self.mujoco_batches) < 1:
            raise SafegilError(f"mujoco_batches={self.mujoco_batches} must be sizes >= 1 (or none)")
        bad = [d for d in self.devices if d not in ("cpu", "cuda")]
        if bad:
            raise SafegilError(f"devices {bad} not understood; use cpu and/or cuda")
        if "cuda" in self.devices and not torch.cuda.is_available():
            raise SafegilError("device cuda asked for, but torch sees no CUDA device")
        MPPIConfig(self.num_samples, self.horizon, self.top_k)  # validates N, H, K

    @property
    def resolved_devices(self) -> tuple[str, ...]:
        return self.devices or (("cpu", "cuda") if torch.cuda.is_available() else ("cpu",))


def _seconds_per_call(fn: Callable[[], object], min_time_s: float, sync: Callable[[], None]) -> float:
    fn()
    sync()  # warm-up (allocations, kernels)
    times: list[float] = []
    while len(times) < 2 or sum(times) < min_time_s:
        start = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def _pytorch_mppi_solver(system, scenes: SceneBatch, config: BenchConfig, device: str):
    """pytorch_mppi configured for the same game: N, H, bounds |w| <= u_bar - d_bar, min-over-horizon cost.

    pytorch_mppi minimizes, so the terminal-state cost is -min_k l(x_k) over its stored (M, K, T, nx) states;
    MPPI_Batched has no terminal cost, so states are solved in a loop over one MPPI instance.
    """
    from pytorch_mppi import MPPI

    bound = float(system.u_half_range[0]) - config.d_bar
    one_scene = scenes.index(0).to(device)

    def dynamics(x, u):  # (K, nx), (K, nu) -> (K, nx)
        return system.step(x, u)

    def running_cost(x, u):  # (K,)
        return torch.zeros(x.shape[0], device=x.device)

    def terminal_cost(states, actions):  # (M, K, T, nx) -> (M, K)
        return -system.margin(states.reshape(1, -1, system.nx), one_scene).reshape(states.shape[:3]).amin(-1)

    ctrl = MPPI(dynamics, running_cost, system.nx, torch.eye(1, device=device) * bound**2,
                num_samples=config.num_samples, horizon=config.horizon, device=device,
                terminal_state_cost=terminal_cost, lambda_=0.05, u_min=torch.tensor([-bound], device=device),
                u_max=torch.tensor([bound], device=device))

    def solve(states: torch.Tensor) -> list[torch.Tensor]:
        out = []
        for x in states:
            ctrl.reset()
            out.append(ctrl.command(x, shift_nominal_trajectory=False))
        return out

    return solve


def run(config: BenchConfig) -> Path:
    from pipelines.verify import default_scene_path
    from safegil_data.hj import scene_bounds

    torch.manual_seed(config.seed)  # pytorch_mppi samples from the global torch RNG
    system = make_system("dubins")
    scene = load_scene(default_scene_path())
    (x0, x1), (y0, y1) = scene_bounds(scene)
    mppi_config = MPPIConfig(config.num_samples, config.horizon, config.top_k)
    rows = []
    with staged_output(config.out_dir, overwrite=config.overwrite) as stage:
        n_rows = len(config.batches) * len(config.resolved_devices)
        with progress_bar("benchmark rows", total=n_rows, unit="rows") as advance:
            for device in config.resolved_devices:
                sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
                scenes = SceneBatch.from_scenes([scene], device=device)
                adversaries = {v: MPPIAdversary(step_loop_model(system) if v == "step-loop" else system, mppi_config,
                                                device=device, compile=v == "compiled") for v in config.variants}
                peer = _pytorch_mppi_solver(system, scenes, config, device) if config.peer else None
                for batch in config.batches:
                    gen = torch.Generator().manual_seed(config.seed + batch)
                    low = torch.tensor([x0, y0, -3.14159])
                    high = torch.tensor([x1, y1, 3.14159])
                    states = (low + (high - low) * torch.rand(batch, 3, generator=gen)).to(device)  # (B, 3)
                    theirs = None
                    if peer is not None:
                        theirs = _seconds_per_call(lambda s=states, p=peer: p(s), config.min_time_s, sync)
                    for variant, adversary in adversaries.items():
                        ours = _seconds_per_call(
                            lambda s=states, g=gen, a=adversary, sc=scenes: a.solve(s, sc, config.d_bar, generator=g),
                            config.min_time_s, sync)
                        steps = batch * config.num_samples * config.horizon
                        rows.append({
                            "batch": batch, "device": device, "variant": variant,
                            "num_samples": config.num_samples, "horizon": config.horizon,
                            "safegil_states_per_s": batch / ours, "safegil_sample_steps_per_s": steps / ours,
                            "pytorch_mppi_states_per_s": None if theirs is None else batch / theirs,
                            "pytorch_mppi_sample_steps_per_s": None if theirs is None else steps / theirs,
                            "speedup": None if theirs is None else theirs / ours})
                    advance(1)
        mujoco_rows = _mujoco_rows(config) if config.mujoco_batches else []
        import pytorch_mppi

        report = {"rows": rows, "mujoco_rows": mujoco_rows, "config": to_jsonable(config),
                  "environment": {
                      "torch": torch.__version__, "threads": torch.get_num_threads(),
                      "pytorch_mppi": getattr(pytorch_mppi, "__version__", "0.9.x"),
                      "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None}}
        write_json(stage / "bench_mppi.json", report)
        (stage / "bench_mppi.md").write_text(format_table(rows) + "\n\n" + format_mujoco_table(mujoco_rows) + "\n")
    return config.out_dir


def _mujoco_rows(config: BenchConfig) -> list[dict]:
    """The adversary through the 6-DoF MuJoCo quadrotor (closed-loop cascade at the physics rate), against the
    raw open-loop ``mujoco.rollout`` of the same model, thread count and number of copies: the limit."""
    system = make_system("quadrotor")
    full = system.adversary_dynamics()["mujoco"]()
    mppi = MPPIConfig(config.num_samples, config.horizon, min(config.top_k, config.num_samples))
    adversary = MPPIAdversary(full, mppi)
    per_command = full.rollout.controller.physics_steps_per_command
    scene = system.sample_scene(np.random.default_rng(config.seed))
    rows = []
    with progress_bar("MuJoCo rows", total=len(config.mujoco_batches), unit="rows") as advance:
        for batch in config.mujoco_batches:
            rng = np.random.default_rng(config.seed + batch)
            x = torch.from_numpy(np.stack([system.sample_state(rng, scene) for _ in range(batch)]))  # (B, nx)
            states = full.adversary_state(x)
            scenes = SceneBatch.from_scenes([scene] * batch)
            gens = [torch.Generator().manual_seed(config.seed + i) for i in range(batch)]
            d_bar = 0.5 * float(system.u_half_range[0])
            ours = _seconds_per_call(
                lambda s=states, sc=scenes, d=d_bar, g=gens: adversary.solve(s, sc, d, generator=g),
                config.min_time_s, lambda: None)
            copies = min(batch, adversary.chunk) * mppi.num_samples  # copies per pool call
            raw = full.rollout.raw_steps_per_s(copies, per_command, config.min_time_s)
            physics = batch * mppi.num_samples * mppi.horizon * per_command / ours
            rows.append({"batch": batch, "system": "quadrotor", "dynamics": full.describe(),
                         "num_samples": mppi.num_samples, "horizon": mppi.horizon, "states_per_s": batch / ours,
                         "sample_steps_per_s": batch * mppi.num_samples * mppi.horizon / ours,
                         "physics_steps_per_s": physics, "raw_rollout_steps_per_s": raw, "ratio_to_raw": physics / raw,
                         "threads": len(full.rollout.datas)})
            advance(1)
    full.rollout.close()
    return rows


def format_mujoco_table(rows: list[dict]) -> str:
    lines = ["| world | batch B | N | H | states/s | sample-steps/s | physics steps/s | raw mujoco.rollout steps/s "
             "| ratio |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| 6-DoF MuJoCo quadrotor ({r['threads']} threads) | {r['batch']} | {r['num_samples']} | "
                     f"{r['horizon']} | {r['states_per_s']:.2f} | {r['sample_steps_per_s']:,.0f} | "
                     f"{r['physics_steps_per_s']:,.0f} | {r['raw_rollout_steps_per_s']:,.0f} | "
                     f"{r['ratio_to_raw']:.2f} |")
    return "\n".join(lines)


def format_table(rows: list[dict]) -> str:
    def num(v, fmt):
        return "n/a" if v is None else format(v, fmt)

    lines = ["| device | safegil variant | batch B | safegil states/s | pytorch_mppi states/s | speedup "
             "| safegil M sample-steps/s |", "|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['device']} | {r['variant']} | {r['batch']} | {num(r['safegil_states_per_s'], ',.0f')} | "
                     f"{num(r['pytorch_mppi_states_per_s'], ',.1f')} | {num(r['speedup'], '.1f')}x | "
                     f"{r['safegil_sample_steps_per_s'] / 1e6:,.1f} |")
    return "\n".join(lines)


cli = typer.Typer(no_args_is_help=True, help="Throughput benchmarks.")


@cli.command("mppi")
@one_line_errors
def mppi_command(
    out: Annotated[Path, typer.Option("--out", help="Output directory (bench_mppi.json, bench_mppi.md).")],
    batches: Annotated[str, typer.Option(help="Comma-separated batch sizes (states per call).")] = "1,64,1024",
    samples: Annotated[int, typer.Option("--samples", "-N", help="Sampled sequences per state.")] = 1000,
    horizon: Annotated[int, typer.Option("--horizon", "-H", help="Horizon in steps of 0.1 s.")] = 20,
    min_time: Annotated[float, typer.Option(help="Seconds each measurement repeats for (at least 2 runs).")] = 1.0,
    peer: Annotated[bool, typer.Option(help="Also time pytorch_mppi on the same problem.")] = True,
    variants: Annotated[str, typer.Option(help="safegil variants: eager, compiled (torch.compile, ~40 s once), "
                                               "step-loop (the generic loop, no closed form).")
                        ] = "eager,compiled,step-loop",
    mujoco_batches: Annotated[str, typer.Option(help="Batch sizes through the 6-DoF MuJoCo quadrotor; '' = none.")
                              ] = "1,16",
    devices: Annotated[str, typer.Option(help="Comma-separated: cpu, cuda; empty = cpu (+ cuda if present).")] = "",
    overwrite: Annotated[bool, typer.Option(help="Replace an existing output directory.")] = False,
) -> None:
    """States solved per second (N x H sample-steps each) for the MPC-SafeGIL adversary vs pytorch_mppi."""
    config = BenchConfig(out_dir=out, batches=int_list("--batches", batches), num_samples=samples, horizon=horizon,
                         min_time_s=min_time, peer=peer, variants=tuple(v for v in variants.split(",") if v),
                         mujoco_batches=int_list("--mujoco-batches", mujoco_batches) if mujoco_batches else (),
                         devices=tuple(d for d in devices.split(",") if d), overwrite=overwrite)
    path = run(config)
    report = json.loads((path / "bench_mppi.json").read_text())
    typer.echo(format_table(report["rows"]))
    if report["mujoco_rows"]:
        typer.echo(format_mujoco_table(report["mujoco_rows"]))
    typer.echo(f"wrote {path}/bench_mppi.json")


BENCH_COLLECT_SYSTEMS = ("quadrotor", "unicycle")


@dataclass(frozen=True)
class CollectBenchConfig:
    out_dir: Path
    system: str = "quadrotor"
    method: str = "mpc-safegil"
    episodes: int = 80  # the paper's quadrotor demonstration count
    seed: int = 0
    compile: bool = False
    overwrite: bool = False

    def __post_init__(self) -> None:
        if self.system not in BENCH_COLLECT_SYSTEMS:
            raise SafegilError(f"system={self.system!r}: bench collect times {' or '.join(BENCH_COLLECT_SYSTEMS)} "
                               "at the paper's configuration")
        if not 1 <= self.episodes <= 10_000:
            raise SafegilError(f"episodes={self.episodes} must be in [1, 10,000]")


def run_collect(config: CollectBenchConfig) -> Path:
    """The `collect` stage at the system's paper configuration, timed end to end (writing and recording included)."""
    from pipelines import collect as collect_stage
    from safegil_data.collection import CollectionConfig

    collection = CollectionConfig(config.system, config.method, config.episodes, seed=config.seed,
                                  compile=config.compile)
    resolved = collection.resolved()
    with staged_output(config.out_dir, overwrite=config.overwrite) as stage:
        start = time.perf_counter()
        collect_stage.run(collect_stage.CollectConfig(out_dir=stage / "dataset", collection=collection))
        wall = time.perf_counter() - start
        summary = json.loads((stage / "dataset" / "safegil" / "summary.json").read_text())
        report = {"system": config.system, "method": config.method, "episodes": config.episodes,
                  "adversary": resolved.adversary.to_dict(), "expert": to_jsonable(resolved.expert),
                  "d_bar_max_fraction": resolved.d_bar_max_fraction, "frames": summary["frames"],
                  "terminations": summary["terminations"], "collect_write_record_s": summary["seconds"],
                  "frames_per_s": summary["frames_per_s"], "wall_s_including_lerobot_import": wall,
                  "threads": torch.get_num_threads(), "compile": config.compile}
        write_json(stage / "bench_collect.json", report)
    return config.out_dir


@dataclass(frozen=True)
class WriteBenchConfig:
    out_dir: Path
    episodes: int = 100
    frames_per_episode: int = 200
    seed: int = 0
    overwrite: bool = False

    def __post_init__(self) -> None:
        if not 1 <= self.episodes <= 100_000 or not 1 <= self.frames_per_episode <= 100_000:
            raise SafegilError(f"episodes={self.episodes} and frames={self.frames_per_episode} must each be in "
                               "[1, 100,000]")


def run_write(config: WriteBenchConfig) -> Path:
    """Frames/s of the state-only fast path against lerobot's default per-episode path, and a file comparison."""
    import numpy as np

    from safegil_data.collection import Episode
    from safegil_data.dataset import differing_files, quiet_lerobot, write_episodes
    from safegil_data.scenes import Obstacle, Scene

    quiet_lerobot()
    import lerobot.datasets.lerobot_dataset  # noqa: F401  (import time is not write time)

    system = make_system("quadrotor")
    rng = np.random.default_rng(config.seed)
    t = config.frames_per_episode

    def random_episode(i: int) -> Episode:
        def f(*shape):
            return rng.standard_normal((t, *shape)).astype(np.float32)

        return Episode(i, i, Scene((Obstacle(1.0, 1.0, 0.5),)), "success", f(system.n_obs), f(system.nx),
                       f(system.nu), f(system.nu), f(system.nu), f(), np.abs(f(system.nu)), f(system.nx)[0])

    episodes = [random_episode(i) for i in range(config.episodes)]
    frames = config.episodes * t
    with staged_output(config.out_dir, overwrite=config.overwrite) as stage:
        timings = {}
        for name, fast in (("safegil_fast_path", True), ("lerobot_default", False)):
            start = time.perf_counter()
            write_episodes(stage / name, "local/bench", system, "bench", episodes, fast=fast)
            timings[name] = time.perf_counter() - start
        fast_root, slow_root = stage / "safegil_fast_path", stage / "lerobot_default"
        files = sorted(str(p.relative_to(fast_root)) for p in fast_root.rglob("*") if p.is_file())
        differ = differing_files(fast_root, slow_root)
        report = {"episodes": config.episodes, "frames": frames, "files_compared": files,
                  "identical_files": not differ, "differing_files": differ,
                  **{f"{k}_s": v for k, v in timings.items()},
                  **{f"{k}_frames_per_s": frames / v for k, v in timings.items()}}
        for name in timings:
            shutil.rmtree(stage / name)
        write_json(stage / "bench_write.json", report)
    return config.out_dir


@dataclass(frozen=True)
class TrainBenchConfig:
    out_dir: Path
    batches: tuple[int, ...] = (64, 256, 1024)
    episodes: int = 80  # quadrotor demonstrations in the benchmark dataset (the paper's count)
    fast_steps: int = 1000  # optimizer steps timed on the fast path (each measurement)
    default_frames: int = 8192  # lerobot's default path is timed over this many frames (steps = frames / batch)
    repeats: int = 3  # each rate is the best of this many measurements (the machine's speed drifts)
    threads: int = 1  # torch's CPU threads while training (safegil train's --threads), for both paths
    seed: int = 0
    overwrite: bool = False

    def __post_init__(self) -> None:
        if not self.batches or min(self.batches) < 1:
            raise SafegilError(f"batches={self.batches} must be one or more sizes >= 1")
        if min(self.episodes, self.fast_steps, self.default_frames, self.repeats, self.threads) < 1:
            raise SafegilError(f"episodes={self.episodes}, fast_steps={self.fast_steps}, default_frames="
                               f"{self.default_frames}, repeats={self.repeats} and threads={self.threads} must be "
                               ">= 1")


def run_train(config: TrainBenchConfig) -> Path:
    """Optimizer steps/s of lerobot's training loop on a quadrotor dataset: the fast data path vs the default.

    Each rate is (steps_long - steps_short) / (seconds_long - seconds_short) of two whole `train` runs, so
    the set-up both share (dataset load, policy, checkpoint writing) cancels out; the two paths are measured in
    turn, ``repeats`` times, and each keeps its best rate (a slower run is the machine, not the path).
    """
    from pipelines import collect as collect_stage
    from pipelines import train as train_stage
    from safegil_data.collection import CollectionConfig
    from safegil_data.training import quiet_lerobot_training

    def seconds(stage: Path, name: str, steps: int, batch: int, fast: bool) -> float:
        out = stage / "runs" / name
        start = time.perf_counter()
        with quiet_lerobot_training():  # the bench's own bar tells the progress; 19 runs' logs would bury it
            train_stage.run(train_stage.TrainConfig(dataset=stage / "dataset", out_dir=out, seeds=(config.seed,),
                                                    steps=steps, batch_size=batch, fast_data=fast, log_freq=0,
                                                    threads=config.threads))
        elapsed = time.perf_counter() - start
        shutil.rmtree(out)
        return elapsed

    with staged_output(config.out_dir, overwrite=config.overwrite) as stage:
        collect_stage.run(collect_stage.CollectConfig(
            out_dir=stage / "dataset", record=False,
            collection=CollectionConfig("quadrotor", "none", config.episodes, seed=config.seed)))
        seconds(stage, "warm-up", 2, 64, True)  # first-call imports and allocations are nobody's step time
        rows = []
        with progress_bar("bench train", 2 * len(config.batches) * config.repeats, "measurements") as advance:
            for batch in config.batches:
                rates: dict[bool, list[float]] = {True: [], False: []}
                for _ in range(config.repeats):
                    for fast, steps in ((True, config.fast_steps), (False, max(4, config.default_frames // batch))):
                        short = max(1, steps // 10)
                        t_short = seconds(stage, "short", short, batch, fast)
                        t_long = seconds(stage, "long", short + steps, batch, fast)
                        rates[fast].append(steps / max(t_long - t_short, 1e-9))
                        advance(1)
                best = {fast: max(measured) for fast, measured in rates.items()}
                rows.append({"batch": batch, "safegil_steps_per_s": best[True],
                             "lerobot_default_steps_per_s": best[False], "speedup": best[True] / best[False],
                             "safegil_measured_steps_per_s": rates[True],
                             "lerobot_default_measured_steps_per_s": rates[False]})
        shutil.rmtree(stage / "dataset")
        shutil.rmtree(stage / "runs", ignore_errors=True)
        write_json(stage / "bench_train.json", {"rows": rows, "config": to_jsonable(config),
                                                "dataset": f"quadrotor, method none, {config.episodes} episodes"})
    return config.out_dir


@cli.command("train")
@one_line_errors
def train_command(
    out: Annotated[Path, typer.Option("--out", help="Output directory (bench_train.json).")],
    batches: Annotated[str, typer.Option(help="Batch sizes, comma-separated.")] = "64,256,1024",
    episodes: Annotated[int, typer.Option(help="Quadrotor demonstrations in the benchmark dataset.")] = 80,
    fast_steps: Annotated[int, typer.Option(help="Steps timed on the fast path per measurement.")] = 1000,
    repeats: Annotated[int, typer.Option(help="Measurements per path and batch; each keeps its best.")] = 3,
    threads: Annotated[int, typer.Option(help="Torch CPU threads while training, for both paths (as train's "
                                              "--threads).")] = 1,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing output directory.")] = False,
) -> None:
    """Training steps/s through lerobot's loop: safegil's in-memory batches vs lerobot's per-item loading."""
    path = run_train(TrainBenchConfig(out_dir=out, batches=int_list("--batches", batches), episodes=episodes,
                                      fast_steps=fast_steps, repeats=repeats, threads=threads,
                                      overwrite=overwrite))
    r = json.loads((path / "bench_train.json").read_text())
    typer.echo("| batch | safegil steps/s | lerobot default steps/s | speedup |\n|---:|---:|---:|---:|")
    for row in r["rows"]:
        typer.echo(f"| {row['batch']} | {row['safegil_steps_per_s']:,.1f} | {row['lerobot_default_steps_per_s']:,.1f} "
                   f"| {row['speedup']:.1f}x |")
    typer.echo(f"wrote {path}/bench_train.json")


@cli.command("collect")
@one_line_errors
def collect_command(
    out: Annotated[Path, typer.Option("--out", help="Output directory (bench_collect.json and the dataset).")],
    system: Annotated[str, typer.Option(help="quadrotor or unicycle.")] = "quadrotor",
    method: Annotated[str, typer.Option(help="Injector.")] = "mpc-safegil",
    episodes: Annotated[int, typer.Option(help="Demonstrations (paper: 80).")] = 80,
    compile: Annotated[bool, typer.Option(help="torch.compile the adversary (~40 s once).")] = False,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing output directory.")] = False,
) -> None:
    """Wall time and frames/s of `collect` at the system's paper configuration (default: 80 quadrotor demos)."""
    path = run_collect(CollectBenchConfig(out_dir=out, system=system, method=method, episodes=episodes,
                                          compile=compile, overwrite=overwrite))
    r = json.loads((path / "bench_collect.json").read_text())
    typer.echo(f"{r['episodes']} {r['system']} episodes ({r['method']}), {r['frames']:,} frames: "
               f"{r['collect_write_record_s']:.1f} s collect + write + record ({r['frames_per_s']:,.0f} frames/s), "
               f"{r['wall_s_including_lerobot_import']:.1f} s with lerobot's import")


@cli.command("write")
@one_line_errors
def write_command(
    out: Annotated[Path, typer.Option("--out", help="Output directory (bench_write.json).")],
    episodes: Annotated[int, typer.Option(help="Episodes to write.")] = 100,
    frames: Annotated[int, typer.Option(help="Frames per episode.")] = 200,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing output directory.")] = False,
) -> None:
    """Dataset writing frames/s: safegil's state-only path vs lerobot's default, checking they write the same."""
    path = run_write(WriteBenchConfig(out_dir=out, episodes=episodes, frames_per_episode=frames,
                                      overwrite=overwrite))
    r = json.loads((path / "bench_write.json").read_text())
    typer.echo(f"{r['frames']:,} frames: safegil fast path {r['safegil_fast_path_frames_per_s']:,.0f} frames/s, "
               f"lerobot default {r['lerobot_default_frames_per_s']:,.0f} frames/s; identical files: "
               f"{r['identical_files']}")


@dataclass(frozen=True)
class ScaleBenchConfig:
    out_dir: Path
    workers: tuple[int, ...] = (1, 2)  # Ray workers per row; each row is one full-order collection
    system: str = "quadruped"  # a system whose adversary can roll out a full-order simulator
    dynamics: str = "mujoco"  # that simulator: the adversary's samples and the episodes run in it
    episodes: int = 8
    batch_size: int = 4  # episodes per Ray task (one wave)
    num_samples: int | None = None  # the adversary's N, H, K; None = the system's preset (its collection budget)
    horizon: int | None = None
    top_k: int | None = None
    seed: int = 0
    overwrite: bool = False

    def __post_init__(self) -> None:
        if not self.workers or min(self.workers) < 1:
            raise SafegilError(f"workers={self.workers} must be one or more counts >= 1")
        if self.episodes < 1 or self.batch_size < 1:
            raise SafegilError(f"episodes={self.episodes} and batch_size={self.batch_size} must be >= 1")
        self.collection()  # the system, its full-order world and N, H, K, before any cluster starts

    def collection(self):
        """The measured collection: MPC-SafeGIL with the adversary (and the episodes) in the full-order world."""
        from safegil_data.collection import CollectionConfig

        base = CollectionConfig(system=self.system, method="mpc-safegil", episodes=self.episodes, seed=self.seed,
                                batch_size=self.batch_size, adversary_dynamics=self.dynamics, dynamics=self.dynamics)
        system = base.make_system()
        if self.dynamics == system.reduced_order_dynamics:
            raise SafegilError(f"dynamics {self.dynamics!r} is system {self.system!r}'s reduced-order model; the "
                               "benchmark measures a full-order collection")
        return base.with_adversary(**{k: getattr(self, k) for k in ("num_samples", "horizon", "top_k")
                                      if getattr(self, k) is not None})


def run_scale(config: ScaleBenchConfig) -> Path:
    """Episodes/s of one full-order collection with 1, 2, ... Ray workers, side by side; each worker gets
    cores / workers simulator threads so that workers do not thrash."""
    from safegil_data.distributed import ClusterConfig, collect_on_cluster, ray_cluster

    collection = config.collection()
    rows, reference = [], None
    with staged_output(config.out_dir, overwrite=config.overwrite) as stage:
        with progress_bar("scaling rows", total=len(config.workers), unit="rows") as advance:
            for workers in config.workers:
                cluster = ClusterConfig(workers=workers)
                start = time.perf_counter()
                with ray_cluster(cluster):
                    pass
                startup = time.perf_counter() - start
                episodes: list = []
                start = time.perf_counter()
                collect_on_cluster(collection, cluster, start=0, on_episode=episodes.append, on_step=lambda n: None,
                                   on_finish=lambda t: None)
                seconds = time.perf_counter() - start
                frames = [e.action for e in episodes]
                same = reference is None or all(np.array_equal(a, b) for a, b in zip(frames, reference, strict=True))
                reference = reference or frames
                rows.append({"workers": workers, "episodes": len(episodes), "frames": int(sum(len(f) for f in frames)),
                             "seconds": seconds, "cluster_start_stop_s": startup,
                             "episodes_per_s": len(episodes) / seconds,
                             "episodes_per_s_without_start": len(episodes) / max(seconds - startup, 1e-9),
                             "same_episodes_as_first_row": same})
                advance(1)
        for row in rows:
            row["speedup"] = row["episodes_per_s"] / rows[0]["episodes_per_s"]
        write_json(stage / "bench_scale.json", {"rows": rows, "config": to_jsonable(config),
                                                "adversary": collection.adversary.to_dict()})
        (stage / "bench_scale.md").write_text(format_scale_table(rows) + "\n")
    return config.out_dir


def format_scale_table(rows: list[dict]) -> str:
    lines = ["| workers | episodes | frames | seconds | of it Ray start + stop | episodes/s | speedup "
             "| same episodes |", "|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        lines.append(f"| {r['workers']} | {r['episodes']} | {r['frames']} | {r['seconds']:.1f} | "
                     f"{r['cluster_start_stop_s']:.1f} | {r['episodes_per_s']:.3f} | {r['speedup']:.2f}x | "
                     f"{'yes' if r['same_episodes_as_first_row'] else 'NO'} |")
    return "\n".join(lines)


@cli.command("scale")
@one_line_errors
def scale_command(
    out: Annotated[Path, typer.Option("--out", help="Output directory (bench_scale.json, bench_scale.md).")],
    workers: Annotated[str, typer.Option(help="Comma-separated Ray worker counts, one row each.")] = "1,2",
    system: Annotated[str, typer.Option(help="A system with a full-order simulator (quadruped, quadrotor).")
                      ] = "quadruped",
    episodes: Annotated[int, typer.Option(help="Episodes per row.")] = 8,
    batch_size: Annotated[int, typer.Option(help="Episodes per Ray task.")] = 4,
    samples: Annotated[int | None, typer.Option("--samples", "-N", help="Adversary samples; default: preset.")
                       ] = None,
    horizon: Annotated[int | None, typer.Option("--horizon", "-H", help="Adversary horizon, steps; default: preset.")
                       ] = None,
    top_k: Annotated[int | None, typer.Option("--top-k", "-K", help="Adversary top K; default: preset.")] = None,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing output directory.")] = False,
) -> None:
    """Episodes/s of a full-order collection (adversary and episodes in the system's MuJoCo world) on 1, 2, ...
    Ray workers."""
    config = ScaleBenchConfig(out_dir=out, workers=int_list("--workers", workers), system=system, episodes=episodes,
                              batch_size=batch_size, num_samples=samples, horizon=horizon, top_k=top_k,
                              overwrite=overwrite)
    path = run_scale(config)
    typer.echo(format_scale_table(json.loads((path / "bench_scale.json").read_text())["rows"]))
    typer.echo(f"wrote {path}/bench_scale.json")



@dataclass(frozen=True)
class QuadrupedBenchConfig:
    out_dir: Path
    robots: int = 100  # for the fall rate under random command switching
    seconds: float = 40.0  # per robot
    seed: int = 0
    overwrite: bool = False

    def __post_init__(self) -> None:
        if self.robots < 1 or not self.seconds > 0:
            raise SafegilError(f"robots={self.robots} must be >= 1 and seconds={self.seconds} > 0")


def run_quadruped(config: QuadrupedBenchConfig) -> Path:
    """The Go1-class trot: commanded vs achieved (v, omega) over a grid of the command box (steady part), and the
    fall rate under random command switching every U(0.2, 1) s."""
    from safegil_data.quadruped import model as quadruped
    from safegil_data.quadruped.trot import COMMAND_RATE_HZ, random_switching, simulate

    grid = np.array([(v, w) for v in (-0.5, 0.0, 0.5, 1.0, 1.5) for w in (-1.0, 0.0, 1.0)])  # (15, 2)
    with staged_output(config.out_dir, overwrite=config.overwrite) as stage:
        with progress_bar("quadruped: tracking grid, then random switching", total=None):
            start = time.perf_counter()
            tracked = simulate(lambda t, prev: grid * (t >= 0.5), robots=len(grid), seconds=6.0)
            steady = tracked["velocity"][tracked["t"] > 3.0].mean(axis=0)  # (15, 2) after ramp and settling
            switching = simulate(random_switching(np.random.default_rng(config.seed), config.robots),
                                 robots=config.robots, seconds=config.seconds)
            seconds = time.perf_counter() - start
        rows = [{"command": [float(a), float(b)], "achieved": [float(c), float(d)], "fell": bool(f)}
                for (a, b), (c, d), f in zip(grid, steady, tracked["fallen"], strict=True)]
        report = {"tracking": rows, "falls": int(switching["fallen"].sum()), "robots": config.robots,
                  "robot_seconds": config.robots * config.seconds,
                  "fall_rate": float(switching["fallen"].mean()),
                  "physics": {"timestep_s": quadruped.PHYSICS_DT_S, "command_rate_hz": COMMAND_RATE_HZ,
                              "substeps_per_command": round(1 / (COMMAND_RATE_HZ * quadruped.PHYSICS_DT_S)),
                              "integrator": "implicitfast", "contacts": "feet (2 cm spheres) on a plane, condim 3",
                              "joint_pd": [quadruped.KP_N_M_RAD, quadruped.KV_N_M_S_RAD]},
                  "wall_s": seconds, "config": to_jsonable(config)}
        write_json(stage / "bench_quadruped.json", report)
        (stage / "bench_quadruped.md").write_text(format_quadruped_table(report) + "\n")
    return config.out_dir


def format_quadruped_table(report: dict) -> str:
    lines = ["| commanded v (m/s) | commanded ω (rad/s) | achieved v | achieved ω | fell |",
             "|---:|---:|---:|---:|---|"]
    for r in report["tracking"]:
        lines.append(f"| {r['command'][0]:+.1f} | {r['command'][1]:+.1f} | {r['achieved'][0]:+.2f} | "
                     f"{r['achieved'][1]:+.2f} | {'yes' if r['fell'] else 'no'} |")
    lines.append(f"\nRandom command switching: {report['falls']} of {report['robots']} robots fell in "
                 f"{report['robot_seconds']:,.0f} robot-seconds.")
    return "\n".join(lines)


@cli.command("quadruped")
@one_line_errors
def quadruped_command(
    out: Annotated[Path, typer.Option("--out", help="Output directory (bench_quadruped.json, .md).")],
    robots: Annotated[int, typer.Option(help="Robots under random command switching.")] = 100,
    seconds: Annotated[float, typer.Option(help="Seconds per robot.")] = 40.0,
    seed: Annotated[int, typer.Option(help="Seed of the random commands.")] = 0,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing output directory.")] = False,
) -> None:
    """The Go1-class quadruped's trot: command tracking over the box and the fall rate under random switching."""
    path = run_quadruped(QuadrupedBenchConfig(out_dir=out, robots=robots, seconds=seconds, seed=seed,
                                              overwrite=overwrite))
    typer.echo(format_quadruped_table(json.loads((path / "bench_quadruped.json").read_text())))
    typer.echo(f"wrote {path}/bench_quadruped.json")
