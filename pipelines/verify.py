"""Stage `verify`: the MPPI disturbance against HJ reachability on the Dubins car (paper Sec. IV-A, Fig. 2)."""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
import typer

from pipelines._cli import one_line_errors
from safegil_data.errors import SafegilError
from safegil_data.hj import HJConfig, scene_bounds, solve_dubins_brt
from safegil_data.mppi import MPPIAdversary, MPPIConfig
from safegil_data.outputs import staged_output, write_json
from safegil_data.progress import progress_bar
from safegil_data.registry import make_system
from safegil_data.scenes import SceneBatch, load_scene, save_scene
from safegil_data.systems.dubins import DubinsCar

DEFAULT_SCENE = "dubins_default.json"


def default_scene_path() -> Path:
    return Path(str(resources.files("safegil_data") / "assets" / "scenes" / DEFAULT_SCENE))


@dataclass(frozen=True)
class VerifyConfig:
    out_dir: Path
    scene: Path | None = None  # scene JSON; None = the shipped default scene
    n_states: int = 100_000  # random free-space states with a non-zero HJ gradient
    d_bar: float = 0.5  # rad/s, disturbance bound (paper: 0.5 * omega_max)
    grad_threshold: float = 0.01  # m/rad; |dV/dtheta| at or below it counts as zero gradient
    mppi: MPPIConfig = field(default_factory=lambda: MPPIConfig(num_samples=1000, horizon=20, top_k=10))
    hj: HJConfig = field(default_factory=HJConfig)
    slice_theta: float = 0.0  # rad, heading of the plotted slice
    slice_resolution: int = 101  # lattice points per axis of the plotted slice
    compile: bool = False  # torch.compile the MPPI rollout
    sweep_states: int = 0  # > 0: also tabulate MSE against N, H, K and lambda on this many of the states
    seed: int = 0
    device: str = "auto"  # auto, cpu, cuda
    overwrite: bool = False

    def __post_init__(self) -> None:
        if self.n_states < 1:
            raise SafegilError(f"n_states={self.n_states} must be >= 1")
        if not self.grad_threshold >= 0:
            raise SafegilError(f"grad_threshold={self.grad_threshold} must be >= 0 m/rad")
        if self.sweep_states < 0:
            raise SafegilError(f"sweep_states={self.sweep_states} must be >= 0")
        if self.slice_resolution < 2:
            raise SafegilError(f"slice_resolution={self.slice_resolution} must be >= 2")
        if self.device not in ("auto", "cpu", "cuda"):
            raise SafegilError(f"device={self.device!r} must be auto, cpu or cuda")

    @property
    def resolved_device(self) -> str:
        if self.device == "auto":
            return "cuda" if torch.cuda.is_available() else "cpu"
        return self.device


def _mppi_disturbance(adversary: MPPIAdversary, states: np.ndarray, scenes: SceneBatch, d_bar: float,
                      generator: torch.Generator, label: str, block: int = 4096) -> np.ndarray:
    out = []
    with progress_bar(label, total=len(states), unit="states") as advance:
        for lo in range(0, len(states), block):
            x = torch.from_numpy(states[lo:lo + block])  # (b, 3)
            out.append(adversary.solve(x, scenes, d_bar, generator=generator).disturbance[:, 0].cpu().numpy())
            advance(len(x))
    return np.concatenate(out)


def _sample_states(rng: np.random.Generator, bounds, n: int, keep) -> tuple[np.ndarray, int]:
    """Uniform states in bounds x [-pi, pi) accepted by ``keep``, until n are found; and the acceptance rate."""
    (x0, x1), (y0, y1) = bounds
    found, drawn = [], 0
    while sum(len(f) for f in found) < n:
        batch = max(4096, 2 * n)
        states = rng.uniform([x0, y0, -math.pi], [x1, y1, math.pi], size=(batch, 3)).astype(np.float32)
        drawn += batch
        found.append(states[keep(states)])
        if drawn > 200 * n + 10**6 and not sum(len(f) for f in found):
            raise SafegilError("no state in the scene has free space and a non-zero HJ gradient; check the scene")
    accepted = np.concatenate(found)
    return accepted[:n], len(accepted) / drawn


def run(config: VerifyConfig) -> Path:
    scene_path = config.scene or default_scene_path()
    scene = load_scene(scene_path)
    if not scene.obstacles:
        raise SafegilError(f"scene {str(scene_path)!r} has no obstacles: nothing to verify against")
    system: DubinsCar = make_system("dubins")
    omega_max = float(system.u_half_range[0])
    if not 0 <= config.d_bar < omega_max:
        raise SafegilError(f"d_bar={config.d_bar} must be in [0, omega_max={omega_max}) rad/s")
    device = config.resolved_device
    bounds = scene_bounds(scene)
    timings: dict[str, float] = {}

    with staged_output(config.out_dir, overwrite=config.overwrite) as stage:
        write_json(stage / "config.json", {**_config_dict(config), "scene_path": str(scene_path),
                                           "resolved_device": device, "bounds": bounds})
        save_scene(scene, stage / "scene.json")
        started = time.perf_counter()
        with progress_bar(f"HJ reachability {config.hj.grid_shape} ({config.hj.accuracy})", total=None):
            hj_solution = solve_dubins_brt(scene, speed=system.speed, omega_max=omega_max, d_bar=config.d_bar,
                                           config=config.hj)
        timings["hj_solve_s"] = hj_solution.solve_s

        scenes = SceneBatch.from_scenes([scene], device=device)
        cpu_scenes = SceneBatch.from_scenes([scene])

        def keep(states: np.ndarray) -> np.ndarray:
            free = system.margin(torch.from_numpy(states)[None], cpu_scenes)[0].numpy() > 0
            grad = hj_solution.grad_theta_at(states)
            return free & (np.abs(grad) > config.grad_threshold)

        t = time.perf_counter()
        rng = np.random.default_rng(config.seed)
        states, acceptance = _sample_states(rng, bounds, config.n_states, keep)
        d_hj, grad = hj_solution.disturbance_at(states, config.grad_threshold)
        inside_brt = hj_solution.value_at(states) <= 0
        timings["sample_states_s"] = time.perf_counter() - t

        adversary = MPPIAdversary(system, config.mppi, device=device, compile=config.compile)
        generator = torch.Generator().manual_seed(config.seed)
        t = time.perf_counter()
        d_mppi = _mppi_disturbance(adversary, states, scenes, config.d_bar, generator, "MPPI disturbance")
        timings["mppi_s"] = time.perf_counter() - t

        # The figure's slice: a lattice over the bounds at one heading, free space only.
        t = time.perf_counter()
        xs = np.linspace(bounds[0][0], bounds[0][1], config.slice_resolution, dtype=np.float32)
        ys = np.linspace(bounds[1][0], bounds[1][1], config.slice_resolution, dtype=np.float32)
        gx, gy = np.meshgrid(xs, ys, indexing="xy")
        lattice = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, config.slice_theta, np.float32)], axis=1)
        lattice = lattice[system.margin(torch.from_numpy(lattice)[None], cpu_scenes)[0].numpy() > 0]
        slice_hj, slice_grad = hj_solution.disturbance_at(lattice, config.grad_threshold)
        slice_zero = np.abs(slice_grad) <= config.grad_threshold
        slice_mppi = _mppi_disturbance(adversary, lattice, scenes, config.d_bar,
                                       torch.Generator().manual_seed(config.seed + 1), "MPPI on the θ slice")
        timings["slice_s"] = time.perf_counter() - t

        diff = d_mppi - d_hj
        slice_keep = ~slice_zero
        report = {
            "mse": float(np.mean(diff**2)),
            "agreement": float(np.mean(np.sign(d_mppi) == np.sign(d_hj))),
            "n_states": len(states),
            "fraction_of_random_states_kept": acceptance,  # free space with a non-zero HJ gradient
            "fraction_inside_brt": float(inside_brt.mean()),
            "mse_inside_brt": float(np.mean(diff[inside_brt] ** 2)) if inside_brt.any() else None,
            "mse_outside_brt": float(np.mean(diff[~inside_brt] ** 2)) if (~inside_brt).any() else None,
            "mppi_zero_fraction": float(np.mean(d_mppi == 0)),
            "slice": {
                "theta_rad": config.slice_theta,
                "n_free_states": len(lattice),
                "n_nonzero_gradient": int(slice_keep.sum()),
                "mse": float(np.mean((slice_mppi - slice_hj)[slice_keep] ** 2)) if slice_keep.any() else None,
                "agreement": float(np.mean((np.sign(slice_mppi) == np.sign(slice_hj))[slice_keep]))
                if slice_keep.any() else None,
            },
            "paper_mse": 0.19,
            "settings": {
                "scene": scene.name, "d_bar_rad_s": config.d_bar, "omega_max_rad_s": omega_max,
                "dt_s": system.dt, "speed_m_s": system.speed, "grad_threshold_m_per_rad": config.grad_threshold,
                "mppi": config.mppi.to_dict(), "hj": config.hj.to_dict(), "seed": config.seed, "device": device,
            },
            "timings_s": {**timings, "mppi_states_per_s": len(states) / timings["mppi_s"],
                          "total_s": time.perf_counter() - started},
        }
        if config.sweep_states:
            t = time.perf_counter()
            rows = _sweep(system, config, states[: config.sweep_states], d_hj[: config.sweep_states], scenes, device)
            report["timings_s"]["sweep_s"] = time.perf_counter() - t
            write_json(stage / "sweep.json", {"rows": rows, "n_states": min(len(states), config.sweep_states)})
            (stage / "sweep.md").write_text(format_sweep(rows) + "\n")
        write_json(stage / "verify.json", report)
        from safegil_data.figures import plot_disturbance_fields
        from safegil_data.recording import record_verification

        title = (f"{scene.name}: MSE {report['mse']:.3f} over {len(states):,} states "
                 f"(agreement {report['agreement']:.1%}; paper MSE 0.19)")
        plot_disturbance_fields(stage / "verify_slice.png", scene, bounds, lattice[:, :2], slice_hj, slice_mppi,
                                slice_zero, theta=config.slice_theta, title=title)
        spacing = float(xs[1] - xs[0])
        record_verification(stage / "verify.rrd", scene, lattice[:, :2], slice_hj, slice_mppi, slice_zero,
                            radius_m=spacing / 2)
    return config.out_dir


SWEEP = {"num_samples": (100, 300, 1000, 3000), "horizon": (5, 10, 20, 30), "top_k": (1, 10, 100),
         "temperature": (0.01, 0.05, 0.5, 5.0)}


def _sweep(system, config: VerifyConfig, states: np.ndarray, d_hj: np.ndarray, scenes: SceneBatch,
           device: str) -> list[dict]:
    """MSE and agreement when one MPPI setting at a time moves away from the run's settings."""
    base = config.mppi.to_dict()
    variants = [dict(base)]
    for key, values in SWEEP.items():
        variants += [{**base, key: v} for v in values if v != base[key]]
    rows = []
    for settings in variants:
        mppi = MPPIConfig(**{**settings, "top_k": min(settings["top_k"], settings["num_samples"])})
        adversary = MPPIAdversary(system, mppi, device=device)
        t = time.perf_counter()
        d = _mppi_disturbance(adversary, states, scenes, config.d_bar, torch.Generator().manual_seed(config.seed),
                              f"sweep N={mppi.num_samples} H={mppi.horizon} K={mppi.top_k} λ={mppi.temperature}")
        rows.append({"num_samples": mppi.num_samples, "horizon": mppi.horizon, "top_k": mppi.top_k,
                     "temperature": mppi.temperature, "mse": float(np.mean((d - d_hj) ** 2)),
                     "agreement": float(np.mean(np.sign(d) == np.sign(d_hj))), "seconds": time.perf_counter() - t})
    return rows


def format_sweep(rows: list[dict]) -> str:
    lines = ["| N | H (steps) | K | λ (m) | MSE | sign agreement | MPPI s |", "|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['num_samples']} | {r['horizon']} | {r['top_k']} | {r['temperature']:g} | "
                     f"{r['mse']:.4f} | {r['agreement']:.2%} | {r['seconds']:.1f} |")
    return "\n".join(lines)


def _config_dict(config: VerifyConfig) -> dict:
    from safegil_data.outputs import to_jsonable

    return to_jsonable(config)


cli = typer.Typer(no_args_is_help=True, help="Check the MPPI disturbance against HJ reachability.")


@cli.command("dubins")
@one_line_errors
def dubins_command(
    out: Annotated[Path, typer.Option("--out", help="Output directory (verify.json, verify_slice.png, verify.rrd).")],
    scene: Annotated[Path | None, typer.Option(help="Scene JSON (obstacles in m); default: the shipped scene.")] = None,
    n_states: Annotated[int, typer.Option(help="Random free-space states with a non-zero HJ gradient.")] = 100_000,
    samples: Annotated[int, typer.Option("--samples", "-N", help="MPPI sampled sequences per state.")] = 1000,
    horizon: Annotated[int, typer.Option("--horizon", "-H", help="MPPI horizon in steps of 0.1 s.")] = 20,
    top_k: Annotated[int, typer.Option("--top-k", "-K", help="MPPI sequences averaged.")] = 10,
    temperature: Annotated[float, typer.Option(help="MPPI temperature lambda (m).")] = MPPIConfig.temperature,
    noise_std: Annotated[float, typer.Option(help="MPPI sampling std, fraction of the |w| bound.")] = 1.0,
    d_bar: Annotated[float, typer.Option(help="Disturbance bound (rad/s); omega_max is 1 rad/s.")] = 0.5,
    grid: Annotated[int, typer.Option(help="HJ grid points per dimension (grid^3 cells).")] = 101,
    accuracy: Annotated[str, typer.Option(help="HJ solver accuracy: low, medium, high, very_high.")] = "high",
    hj_horizon: Annotated[float, typer.Option(help="HJ tube horizon (s).")] = 2.0,
    grad_threshold: Annotated[float, typer.Option(help="|dV/dtheta| (m/rad) at or below it is zero.")] = 0.01,
    slice_resolution: Annotated[int, typer.Option(help="Lattice points per axis of the plotted slice.")] = 101,
    sweep_states: Annotated[int, typer.Option(help="Also tabulate MSE vs N, H, K, lambda on this many states.")
                            ] = 0,
    compile: Annotated[bool, typer.Option(help="torch.compile the MPPI rollout (~2x on CPU, ~40 s once).")
                       ] = False,
    seed: Annotated[int, typer.Option(help="Seed of the state sampler and the MPPI noise.")] = 0,
    device: Annotated[str, typer.Option(help="auto, cpu or cuda.")] = "auto",
    overwrite: Annotated[bool, typer.Option(help="Replace an existing output directory.")] = False,
) -> None:
    """Reproduce the paper's Fig. 2: MPPI d* vs HJ d* on the Dubins car; writes MSE, agreement and timings."""
    config = VerifyConfig(
        out_dir=out, scene=scene, n_states=n_states, d_bar=d_bar, grad_threshold=grad_threshold,
        mppi=MPPIConfig(num_samples=samples, horizon=horizon, top_k=top_k, temperature=temperature,
                        noise_std=noise_std),
        hj=HJConfig(grid_shape=(grid, grid, grid), horizon_s=hj_horizon, accuracy=accuracy),
        slice_resolution=slice_resolution, sweep_states=sweep_states, compile=compile, seed=seed, device=device,
        overwrite=overwrite)
    path = run(config)
    report = json.loads((path / "verify.json").read_text())
    typer.echo(f"MSE {report['mse']:.4f} (paper 0.19), sign agreement {report['agreement']:.2%} "
               f"over {report['n_states']:,} states; HJ {report['timings_s']['hj_solve_s']:.1f} s, "
               f"MPPI {report['timings_s']['mppi_s']:.1f} s")
    typer.echo(f"wrote {path}/verify.json, verify_slice.png, verify.rrd (open: safegil view {path})")


DECISIVE_FRACTION = 0.25  # of the |w| bound: a first action at least this far from the center has a clear sign


@dataclass(frozen=True)
class FullOrderConfig:
    """d* through the system's full-order simulator against d* through its model, and a cheap budget against
    the paper's setting, both through the simulator (issue: the adversary on black-box dynamics)."""

    out_dir: Path
    system: str = "quadrotor"
    dynamics: str = "mujoco"  # the full-order adversary dynamics the system offers
    n_states: int = 500  # random free-space states of random training scenes
    max_margin_m: float = 1.5  # states within this distance of a cylinder, where the disturbance can matter
    paper: MPPIConfig | None = None  # None = the system's preset (quadrotor: N = 1000, H = 30, K = 100)
    budget: MPPIConfig = field(default_factory=lambda: MPPIConfig(num_samples=200, horizon=20, top_k=20))
    d_bar_fraction: float | None = None  # d_bar / u_bar; None = the preset's d_bar_max
    seed: int = 0
    overwrite: bool = False

    def __post_init__(self) -> None:
        from safegil_data.registry import system_names

        if self.system not in system_names(tasks_only=True):
            raise SafegilError(f"unknown system {self.system!r}; choose one of: "
                               f"{', '.join(system_names(tasks_only=True))}")
        if self.n_states < 1:
            raise SafegilError(f"n_states={self.n_states} must be >= 1")
        if not self.max_margin_m > 0:
            raise SafegilError(f"max_margin_m={self.max_margin_m} must be > 0 m")
        if self.d_bar_fraction is not None and not 0 < self.d_bar_fraction < 1:
            raise SafegilError(f"d_bar={self.d_bar_fraction} x u_bar must be in (0, 1)")


def _free_states(system, rng: np.random.Generator, n: int, max_margin_m: float):
    """n (state, scene) pairs: a training scene each and a random state of it at margin in (0, max_margin_m]."""
    scenes, states = [], []
    while len(states) < n:
        scene = system.sample_scene(rng)
        one = SceneBatch.from_scenes([scene])
        for _ in range(100):
            x = np.asarray(system.sample_state(rng, scene), torch.empty((), dtype=system.state_dtype).numpy().dtype)
            if 0 < float(system.margin(torch.from_numpy(x)[None, None], one)[0, 0]) <= max_margin_m:
                scenes.append(scene)
                states.append(x)
                break
    return np.stack(states), scenes


def _solve_all(adversary: MPPIAdversary, dynamics, x: torch.Tensor, scenes: SceneBatch, d_bar: torch.Tensor,
               seeds: list[int], label: str) -> tuple[np.ndarray, float]:
    """d* (n, nu) and w* (n, nu) of every state, in the adversary's own chunks, with a progress bar; and seconds."""
    out, first, start = [], [], time.perf_counter()
    block = adversary.chunk
    with progress_bar(label, total=len(x), unit="states") as advance:
        for lo in range(0, len(x), block):
            hi = min(lo + block, len(x))
            gens = [torch.Generator().manual_seed(s) for s in seeds[lo:hi]]
            result = adversary.solve(dynamics.adversary_state(x[lo:hi]), scenes.index(slice(lo, hi)), d_bar[lo:hi],
                                     generator=gens)
            out.append(result.disturbance.cpu().numpy())
            first.append(result.first_action.cpu().numpy())
            advance(hi - lo)
    return np.concatenate(out), np.concatenate(first), time.perf_counter() - start


def _agreement(a: np.ndarray, b: np.ndarray, decisive: np.ndarray) -> dict:
    """Sign agreement of d* (n, nu): per component, all components of a state, and on decisive components."""
    same = np.sign(a) == np.sign(b)  # (n, nu)
    return {"per_component": float(same.mean()), "all_components": float(same.all(axis=1).mean()),
            "decisive_components": float(same[decisive].mean()) if decisive.any() else None}


def run_full_order(config: FullOrderConfig) -> Path:
    from safegil_data.registry import make_system

    system = make_system(config.system)
    choices = system.adversary_dynamics()
    reduced = system.reduced_order_dynamics
    if config.dynamics not in choices or config.dynamics == reduced:
        offered = [n for n in choices if n != reduced]
        raise SafegilError(f"system {config.system!r} offers no full-order adversary dynamics {config.dynamics!r}; "
                           f"offered: {', '.join(offered) or 'none'}")
    paper = config.paper or system.paper_adversary or system.preset.adversary
    fraction = system.preset.d_bar_max_fraction if config.d_bar_fraction is None else config.d_bar_fraction
    with staged_output(config.out_dir, overwrite=config.overwrite) as stage:
        from safegil_data.outputs import to_jsonable

        write_json(stage / "config.json", {**to_jsonable(config), "paper": paper.to_dict(), "d_bar_fraction": fraction})
        state_ss, noise_ss, budget_ss = np.random.SeedSequence(config.seed).spawn(3)
        states, scene_list = _free_states(system, np.random.default_rng(state_ss), config.n_states,
                                          config.max_margin_m)
        x = torch.from_numpy(states)  # (n, nx)
        scenes = SceneBatch.from_scenes(scene_list)
        d_bar = (fraction * system.u_half_range).expand(len(x), -1).contiguous()  # (n, nu)
        noise_seeds = [int(s) for s in noise_ss.generate_state(len(x), np.uint32)]
        budget_seeds = [int(s) for s in budget_ss.generate_state(len(x), np.uint32)]
        full, model = choices[config.dynamics](), choices[reduced]()
        runs = {}
        # The model runs are cheap: a second noise draw of the paper setting is the sampling-noise ceiling of any
        # comparison between independent draws, and the budget in the model predicts the simulator's.
        for name, dynamics, mppi, seeds in (("model_paper", model, paper, noise_seeds),
                                            ("model_paper_redraw", model, paper, budget_seeds),
                                            ("model_budget", model, config.budget, budget_seeds),
                                            ("full_paper", full, paper, noise_seeds),
                                            ("full_budget", full, config.budget, budget_seeds)):
            adversary = MPPIAdversary(dynamics, mppi)
            runs[name] = _solve_all(adversary, dynamics, x, scenes, d_bar, seeds,
                                    f"d* {name.replace('_', ' ')} (N={mppi.num_samples}, H={mppi.horizon})")
        # A component is decisive where the paper solution pushes clearly (|w*| >= a quarter of its bound):
        # near the center the sign of w* is a coin flip of the sampling, as a zero HJ gradient is for Dubins.
        bound = (system.u_half_range - d_bar).numpy()  # (n, nu)
        decisive = np.abs(runs["full_paper"][1] - system.u_center.numpy()) >= DECISIVE_FRACTION * bound  # (n, nu)
        margins = system.margin(x[:, None], scenes)[:, 0].numpy()  # (n,)
        pairs = {"full_vs_model": ("full_paper", "model_paper"), "budget_vs_paper": ("full_budget", "full_paper"),
                 "model_budget_vs_model_paper": ("model_budget", "model_paper"),
                 "paper_vs_paper_redraw_model": ("model_paper_redraw", "model_paper")}

        def compare(rows: np.ndarray) -> dict:
            return {key: _agreement(runs[a][0][rows], runs[b][0][rows], decisive[rows])
                    for key, (a, b) in pairs.items()}

        bands = [(0.0, 0.5), (0.5, 1.0), (1.0, config.max_margin_m)]
        per_band = [{"margin_m": [lo, hi], "n_states": int(((margins > lo) & (margins <= hi)).sum()),
                     **compare((margins > lo) & (margins <= hi))}
                    for lo, hi in bands if ((margins > lo) & (margins <= hi)).any()]
        overall = compare(np.ones(len(x), bool))
        steps = full.rollout.controller.physics_steps_per_command
        report = {
            "system": config.system, "dynamics": full.describe(), "n_states": len(x),
            "agreement_full_vs_model": overall["full_vs_model"]["per_component"],
            "agreement_budget_vs_paper": overall["budget_vs_paper"]["per_component"],
            "agreement": overall, "decisive_fraction_of_bound": DECISIVE_FRACTION,
            "decisive_components": int(decisive.sum()), "by_margin": per_band,
            "paper_setting": paper.to_dict(), "budget_setting": config.budget.to_dict(), "d_bar": d_bar[0].tolist(),
            "seconds": {name: seconds for name, (_, _, seconds) in runs.items()},
            "full_order_sample_physics_steps_per_s": {
                name: len(x) * mppi.num_samples * mppi.horizon * steps / runs[name][2]
                for name, mppi in (("full_paper", paper), ("full_budget", config.budget))},
            "target": 0.8,
        }
        np.savez(stage / "states.npz", states=states, margin_m=margins,
                 **{f"d_{name}": d for name, (d, _, _) in runs.items()},
                 **{f"w_{name}": w for name, (_, w, _) in runs.items()})
        write_json(stage / "verify_full_order.json", report)
        full.rollout.close()
    return config.out_dir


@cli.command("full-order")
@one_line_errors
def full_order_command(
    out: Annotated[Path, typer.Option("--out", help="Output directory (verify_full_order.json, states.npz).")],
    system: Annotated[str, typer.Option(help="A system with a full-order simulator.")] = "quadrotor",
    dynamics: Annotated[str, typer.Option(help="Its full-order adversary dynamics.")] = "mujoco",
    n_states: Annotated[int, typer.Option(help="Random free-space states (one training scene each).")] = 500,
    max_margin: Annotated[float, typer.Option(help="Largest margin (m) of a sampled state.")] = 1.5,
    budget_samples: Annotated[int, typer.Option(help="Budget setting: samples N.")] = 200,
    budget_horizon: Annotated[int, typer.Option(help="Budget setting: horizon H, steps.")] = 20,
    budget_top_k: Annotated[int, typer.Option(help="Budget setting: top K.")] = 20,
    seed: Annotated[int, typer.Option(help="Seed of states, scenes and sampling noise.")] = 0,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing output directory.")] = False,
) -> None:
    """d* through the full-order simulator vs the model, and a cheap budget vs the paper's N, H, K."""
    config = FullOrderConfig(out_dir=out, system=system, dynamics=dynamics, n_states=n_states,
                             max_margin_m=max_margin,
                             budget=MPPIConfig(num_samples=budget_samples, horizon=budget_horizon, top_k=budget_top_k),
                             seed=seed, overwrite=overwrite)
    path = run_full_order(config)
    report = json.loads((path / "verify_full_order.json").read_text())
    a = report["agreement"]
    typer.echo(f"sign agreement over {report['n_states']} states (decisive components): full-order vs model "
               f"{a['full_vs_model']['per_component']:.1%} ({a['full_vs_model']['decisive_components']:.1%}), "
               f"budget vs paper setting {a['budget_vs_paper']['per_component']:.1%} "
               f"({a['budget_vs_paper']['decisive_components']:.1%}); the paper setting against a second noise draw "
               f"(model): {a['paper_vs_paper_redraw_model']['per_component']:.1%}; target 80 %; "
               f"{sum(report['seconds'].values()):.0f} s")
    typer.echo(f"wrote {path}/verify_full_order.json")
