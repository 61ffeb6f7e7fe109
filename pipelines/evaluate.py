"""Stage `eval`: the paper's protocol, N equally spaced starts in a fixed test scene, success/collision/timeout."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
import typer

from pipelines._cli import one_line_errors
from safegil_data.errors import SafegilError
from safegil_data.evaluation import (
    ExpertController,
    PolicyController,
    PredictiveSafetyFilter,
    SafestController,
    rollout,
)
from safegil_data.figures import plot_rollouts
from safegil_data.outputs import staged_output, to_jsonable, write_json
from safegil_data.registry import make_track_aware_system
from safegil_data.scenes import SceneBatch, load_scene, save_scene
from safegil_data.systems.task import TaskSystem

DYNAMICS = ("model", "mujoco")


def default_test_scene(system: str) -> Path:
    return Path(str(resources.files("safegil_data") / "assets" / "scenes" / f"{system}_test.json"))


@dataclass(frozen=True)
class EvalConfig:
    policy: str  # a checkpoint (pretrained_model dir or `safegil train` output) or "expert"
    system: str
    out_dir: Path
    scene: Path | None = None  # default: the shipped test scene of the system
    track: Path | None = None  # racecar: the track (default: the shipped training track)
    laps: int | None = None  # racecar: laps to complete (default 2)
    starts: int = 100
    max_steps: int | None = None  # default: the system's preset timeout
    dynamics: str = "model"
    safety_filter: bool = False
    filter_horizon: int | None = None  # steps of the predictive safety filter's rollout; default: the system's
    filter_every: int = 1  # steps between the filter's predictions (it holds its verdict in between)
    seed: int = 0
    device: str = "cpu"
    record: bool = True
    overwrite: bool = False

    def __post_init__(self) -> None:
        if self.starts < 1:
            raise SafegilError(f"starts={self.starts} must be >= 1")
        if self.dynamics not in DYNAMICS:
            raise SafegilError(f"dynamics={self.dynamics!r} must be one of {', '.join(DYNAMICS)}")
        if self.policy != "expert" and not Path(self.policy).exists():
            raise SafegilError(f"policy checkpoint {self.policy!r} does not exist (or pass --policy expert)")
        self.make_system()  # an unknown system, or --track / --laps for one without a track, fails here
        if self.scene is not None and self.system == "racecar":
            raise SafegilError("the racecar drives on a track: pass --track FILE (F1TENTH centerline CSV), "
                               "not --scene")

    def make_system(self) -> TaskSystem:
        system = make_track_aware_system(self.system, track=self.track, laps=self.laps)
        if not isinstance(system, TaskSystem):
            raise SafegilError(f"system {self.system!r} has no task to evaluate; choose one of: quadrotor, "
                               "racecar, unicycle")
        return system


def checkpoint_provenance(checkpoint: Path | None) -> dict:
    """Which data and seed a checkpoint came from: method, number of demonstrations, training seed."""
    if checkpoint is None:
        return {"checkpoint": "expert", "method": "expert", "demonstrations": None, "train_seed": None}
    out = {"checkpoint": str(checkpoint), "method": None, "demonstrations": None, "train_seed": None}
    train_config = checkpoint / "train_config.json"
    if train_config.is_file():
        cfg = json.loads(train_config.read_text())
        out["train_seed"] = cfg.get("seed")
        root = Path(cfg.get("dataset", {}).get("root") or "")
        data_config = root / "safegil" / "config.json"
        if data_config.is_file():
            saved = json.loads(data_config.read_text())
            collection = saved["config"]
            rounds = saved.get("dagger", {}).get("rounds", 1) if collection["method"] == "dagger" else 1
            out.update(method=collection["method"], demonstrations=collection["episodes"] * rounds, dataset=str(root))
    return out


def _controller(config: EvalConfig, system: TaskSystem, checkpoint: Path | None):
    if checkpoint is None:
        return ExpertController(system, config.starts, config.seed, config.device)
    nominal = PolicyController(checkpoint, system, config.device)
    if not config.safety_filter:
        return nominal
    horizon = config.filter_horizon or system.safety_filter_horizon
    if system.safety_fallback == "safest":
        fallback = SafestController(system, config.starts, config.seed, horizon, config.device)
    else:
        fallback = ExpertController(system, config.starts, config.seed, config.device)
    return PredictiveSafetyFilter(system, nominal, fallback, horizon, every=config.filter_every)


def evaluate_one(config: EvalConfig, system: TaskSystem, scene, checkpoint: Path | None) -> tuple[dict, object]:
    controller = _controller(config, system, checkpoint)
    starts = system.evaluation_starts(scene, config.starts)
    max_steps = config.max_steps or system.evaluation_max_steps()
    plant = None
    if config.dynamics == "mujoco":
        from safegil_data.mujoco_scene import mujoco_plant

        plant = mujoco_plant(system, scene, config.starts, seed=config.seed)
    start = time.perf_counter()
    result = rollout(system, controller, starts, scene, max_steps, config.device, plant=plant)
    seconds = time.perf_counter() - start
    n = len(result.outcome)
    metrics = {
        "success_rate": result.outcome.count("success") / n,
        "collision_rate": result.outcome.count("collision") / n,
        "timeout_rate": result.outcome.count("timeout") / n,
        "n_episodes": n,
        "mean_min_margin_m": float(np.mean(result.min_margin)),
        "mean_distance_m": float(np.mean(result.distance)),
        "per_start": [{"start": [float(v) for v in s], "outcome": o, "steps": int(k), "min_margin_m": float(m),
                       "distance_m": float(d)}
                      for s, o, k, m, d in zip(starts, result.outcome, result.steps, result.min_margin,
                                               result.distance, strict=True)],
        "seconds": seconds,
    }
    if isinstance(controller, PredictiveSafetyFilter):
        metrics["safety_filter_override_rate"] = controller.overrides / max(controller.decisions, 1)
    return metrics, result


def run(config: EvalConfig) -> Path:
    from pipelines.train import checkpoints

    system = config.make_system()
    if hasattr(system, "track_scene"):
        scene, scene_path = system.track_scene(), system.track.source
    else:
        scene_path = config.scene or default_test_scene(config.system)
        scene = load_scene(scene_path)
    ckpts = [None] if config.policy == "expert" else checkpoints(Path(config.policy))
    with staged_output(config.out_dir, overwrite=config.overwrite) as stage:
        per_checkpoint = []
        for ckpt in ckpts:
            metrics, result = evaluate_one(config, system, scene, ckpt)
            metrics.update(checkpoint_provenance(ckpt))
            per_checkpoint.append((metrics, result))
        summary = {k: float(np.mean([m[k] for m, _ in per_checkpoint])) for k in
                   ("success_rate", "collision_rate", "timeout_rate", "mean_min_margin_m", "mean_distance_m")}
        report = {**summary, "n_episodes": config.starts, "n_checkpoints": len(per_checkpoint),
                  "checkpoints": [m for m, _ in per_checkpoint], "config": to_jsonable(config),
                  "scene_path": str(scene_path), "system": config.system, "policy": config.policy,
                  "system_config": system.describe()}
        if per_checkpoint and "safety_filter_override_rate" in per_checkpoint[0][0]:
            report["safety_filter_override_rate"] = float(np.mean([m["safety_filter_override_rate"]
                                                                   for m, _ in per_checkpoint]))
        report["per_start"] = per_checkpoint[0][0]["per_start"]
        write_json(stage / "metrics.json", report)
        save_scene(scene, stage / "scene.json")
        first = per_checkpoint[0][1]
        plot_rollouts(stage / "rollouts.png", scene, system.outlines(), [s[:, :2] for s in first.states],
                      first.outcome, title=f"{config.system}: {per_checkpoint[0][0]['checkpoint']}")
        if config.record:
            _record(stage / "eval.rrd", system, scene, first, config.out_dir.name)
    return config.out_dir


def _record(path: Path, system: TaskSystem, scene, result, name: str) -> None:
    from safegil_data.recording import CollectionRecorder

    recorder = CollectionRecorder(path, f"eval-{name}", system.control_names)
    try:
        for i, (states, obs, actions, outcome) in enumerate(zip(result.states, result.observations, result.actions,
                                                               result.outcome, strict=True)):
            x = torch.from_numpy(states[:-1])
            rays = system.ray_angles(x).numpy()
            zeros = np.zeros_like(actions)
            margin = system.margin(x[None], SceneBatch.from_scenes([scene]))[0].numpy()
            recorder.add_episode(i, scene, system.dt, states[:-1], margin, zeros, actions, rays,
                                 obs[:, : rays.shape[1]], np.zeros((len(actions), 2), np.float32), outcome,
                                 outlines=system.outlines())
    finally:
        recorder.close()


@one_line_errors
def eval_command(
    policy: Annotated[str, typer.Option(help="Checkpoint (pretrained_model dir or `safegil train` output) or expert.")],
    system: Annotated[str, typer.Option(help="quadrotor, unicycle or racecar.")],
    out: Annotated[Path, typer.Option("--out", help="Output directory (metrics.json, eval.rrd).")],
    scene: Annotated[Path | None, typer.Option(help="Test scene JSON; default: the shipped test scene.")] = None,
    track: Annotated[Path | None, typer.Option(help="racecar: F1TENTH centerline CSV; default: the shipped "
                                                     "training track (the unseen one: assets/tracks/test).")] = None,
    laps: Annotated[int | None, typer.Option(help="racecar: laps to complete (default 2).")] = None,
    starts: Annotated[int, typer.Option(help="Equally spaced lateral starts (paper: 100).")] = 100,
    max_steps: Annotated[int | None, typer.Option(help="Episode limit in steps; default: the preset.")] = None,
    dynamics: Annotated[str, typer.Option(help="model (the data's dynamics) or mujoco (sensors and contacts "
                                               "from a MuJoCo scene).")] = "model",
    safety_filter: Annotated[bool, typer.Option(help="Predictive safety filter (Sec. IV-C).")] = False,
    filter_horizon: Annotated[int | None, typer.Option(help="Safety filter rollout, steps; default: the system's "
                                                            "(15; racecar 50).")] = None,
    filter_every: Annotated[int, typer.Option(help="Steps between the filter's predictions.")] = 1,
    seed: Annotated[int, typer.Option(help="Seed of the expert's samples (expert and safety filter).")] = 0,
    record: Annotated[bool, typer.Option(help="Write eval.rrd.")] = True,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing output directory.")] = False,
) -> None:
    """Closed-loop rollouts from N starts: success, collision and timeout rates, margins, distance travelled."""
    path = run(EvalConfig(policy=policy, system=system, out_dir=out, scene=scene, track=track, laps=laps,
                          starts=starts, max_steps=max_steps, dynamics=dynamics, safety_filter=safety_filter,
                          filter_horizon=filter_horizon, filter_every=filter_every, seed=seed, record=record,
                          overwrite=overwrite))
    m = json.loads((path / "metrics.json").read_text())
    extra = f", filter overrides {m['safety_filter_override_rate']:.1%}" if "safety_filter_override_rate" in m else ""
    typer.echo(f"{m['policy']} on {m['system']} ({m['n_checkpoints']} checkpoint(s), {m['n_episodes']} starts): "
               f"success {m['success_rate']:.1%}, collision {m['collision_rate']:.1%}, timeout "
               f"{m['timeout_rate']:.1%}, distance {m['mean_distance_m']:.1f} m{extra}")
    typer.echo(f"wrote {path}/metrics.json")
