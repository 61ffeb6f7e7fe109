"""Stage `eval`: the paper's protocol, N equally spaced starts in a fixed test scene, success/collision/timeout."""

from __future__ import annotations

import json
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
import typer

from pipelines._cli import check_replay_alone, one_line_errors, recorded_config
from safegil_data.distributed import ClusterConfig
from safegil_data.errors import SafegilError, check_device
from safegil_data.evaluation import (
    ExpertController,
    PolicyController,
    PredictiveSafetyFilter,
    SafestController,
    rollout,
)
from safegil_data.figures import plot_rollouts
from safegil_data.methods import method_info
from safegil_data.outputs import check_not_overlapping, staged_output, to_jsonable, write_json
from safegil_data.progress import progress_bar
from safegil_data.provenance import checkpoint_provenance
from safegil_data.registry import make_track_aware_system, system_names
from safegil_data.scenes import SceneBatch, default_test_scene, load_scene, save_scene, validate_task_scene
from safegil_data.suites import suite_cases
from safegil_data.systems.task import TaskSystem

REPLAY_OPTIONS = {"out", "config", "record", "overwrite", "workers", "ray_address"}  # beside --config


@dataclass(frozen=True)
class EvalConfig:
    policy: str  # a checkpoint (pretrained_model dir or `safegil train` output) or "expert"
    system: str
    out_dir: Path
    scenes: tuple[Path, ...] = ()  # scene files; default: the shipped test scene (none when a suite is asked for)
    tracks: tuple[Path, ...] = ()  # racecar: track files (default: the shipped training track)
    laps: int | None = None  # racecar: laps to complete (default 2)
    suite: int = 0  # unseen scenes drawn from the training distribution (safegil_data.suites)
    scene_seed: int = 0  # the suite's seed: its streams never coincide with a collection's
    starts: int = 100  # per scene or track
    max_steps: int | None = None  # default: the system's preset timeout
    dynamics: str = "model"
    safety_filter: bool = False
    filter_horizon: int | None = None  # steps of the predictive safety filter's rollout; default: the system's
    filter_every: int = 1  # steps between the filter's predictions (it holds its verdict in between)
    seed: int = 0
    device: str = "cpu"
    record: bool = True
    overwrite: bool = False
    cluster: ClusterConfig = ClusterConfig()  # --workers / --ray-address: one Ray task per (checkpoint, scene)

    def __post_init__(self) -> None:
        # resolved: metrics.json records what was evaluated wherever it is read (and --config runs it again)
        object.__setattr__(self, "scenes", tuple(Path(p).resolve() for p in self.scenes))
        object.__setattr__(self, "tracks", tuple(Path(p).resolve() for p in self.tracks))
        if self.policy is not None and self.policy != "expert":
            object.__setattr__(self, "policy", str(Path(self.policy).resolve()))
        if self.starts < 1:
            raise SafegilError(f"starts={self.starts} must be >= 1")
        if self.suite < 0 or self.scene_seed < 0:
            raise SafegilError(f"--scenes={self.suite} and --scene-seed={self.scene_seed} must be >= 0")
        if self.filter_every < 1:
            raise SafegilError(f"--filter-every={self.filter_every} must be >= 1 (steps between predictions)")
        if self.policy != "expert" and not Path(self.policy).exists():
            raise SafegilError(f"policy checkpoint {self.policy!r} does not exist (or pass --policy expert)")
        for path in self.tracks:
            if not path.is_file():
                raise SafegilError(f"track file {str(path)!r} does not exist")
        object.__setattr__(self, "device", check_device(self.device))  # the resolved name is recorded
        check_not_overlapping(self.out_dir, self.inputs)
        system = self.make_system()  # an unknown system, or --track / --laps for one without a track, fails here
        system.evaluation_world(self.dynamics)  # one that the system offers
        if not system.scene_suites and (self.scenes or self.suite):
            raise SafegilError(f"system {self.system!r} drives on a track: pass --track FILE (F1TENTH centerline "
                               "CSV, may be repeated), not --scene or --scenes")
        for path in self.scenes:  # malformed files fail here, before any work
            validate_task_scene(system, load_scene(path))

    @property
    def inputs(self) -> list[Path | None]:
        return [None if self.policy == "expert" else Path(self.policy), *self.scenes, *self.tracks]

    def make_system(self, track: Path | None = None) -> TaskSystem:
        system = make_track_aware_system(self.system, track=track or (self.tracks[0] if self.tracks else None),
                                         laps=self.laps)
        if not isinstance(system, TaskSystem):
            raise SafegilError(f"system {self.system!r} has no task to evaluate; choose one of: "
                               f"{', '.join(system_names(tasks_only=True))}")
        return system


@dataclass
class EvalCase:
    """One scene (or track) of an evaluation, with its system and starts."""

    name: str
    system: TaskSystem
    scene: object
    source: str  # the scene or track file, or how the suite scene was drawn
    starts: np.ndarray  # (S, nx)


def evaluation_cases(config: EvalConfig) -> list[EvalCase]:
    """The scenes (or tracks) of an evaluation, in a fixed order: files as given, then the suite."""
    base = config.make_system()
    if not base.scene_suites:  # track-bound: one system per track
        cases = []
        for track in config.tracks or (None,):
            system = config.make_system(track)
            scene = system.track_scene()
            cases.append(EvalCase(scene.name, system, scene, str(system.track.source),
                                  system.evaluation_starts(scene, config.starts)))
        return cases
    files = config.scenes or (() if config.suite else (default_test_scene(config.system),))
    cases = []
    for path in files:
        scene = validate_task_scene(base, load_scene(path))
        cases.append(EvalCase(scene.name, base, scene, str(path), base.evaluation_starts(scene, config.starts)))
    for scene, starts in suite_cases(base, config.suite, config.scene_seed, config.starts):
        cases.append(EvalCase(scene.name, base, scene, f"suite (scene seed {config.scene_seed})", starts))
    return cases


def evaluation_label(config: EvalConfig, cases: list[EvalCase]) -> str:
    """What the rows of a report are evaluated on: one scene or track, or a suite."""
    if config.suite and not config.scenes:
        return f"suite of {config.suite} scenes (seed {config.scene_seed})"
    names = [c.name for c in cases]
    laps = f", {cases[0].system.laps} lap{'s' if cases[0].system.laps > 1 else ''}" \
        if cases[0].system.track_bound else ""
    return (names[0] if len(names) == 1 else f"{len(names)} {'tracks' if laps else 'scenes'}: "
            + " + ".join(names)) + laps


def _controller(config: EvalConfig, system: TaskSystem, checkpoint: Path | None, batch: int):
    if checkpoint is None:
        return ExpertController(system, batch, config.seed, config.device)
    nominal = PolicyController(checkpoint, system, config.device)
    if not config.safety_filter:
        return nominal
    horizon = config.filter_horizon or system.safety_filter_horizon
    if system.safety_fallback == "safest":
        fallback = SafestController(system, batch, config.seed, horizon, config.device)
    else:
        fallback = ExpertController(system, batch, config.seed, config.device)
    return PredictiveSafetyFilter(system, nominal, fallback, horizon, every=config.filter_every)


RATES = ("success_rate", "collision_rate", "timeout_rate", "mean_min_margin_m", "mean_distance_m")


def _rates(outcomes: list[str], min_margin: np.ndarray, distance: np.ndarray) -> dict:
    n = len(outcomes)
    return {"success_rate": outcomes.count("success") / n, "collision_rate": outcomes.count("collision") / n,
            "timeout_rate": outcomes.count("timeout") / n, "n_episodes": n,
            "mean_min_margin_m": float(np.mean(min_margin)), "mean_distance_m": float(np.mean(distance))}


def evaluate_case(config: EvalConfig, case: EvalCase, checkpoint: Path | None) -> tuple[dict, object]:
    system, scene, starts = case.system, case.scene, case.starts
    controller = _controller(config, system, checkpoint, len(starts))
    max_steps = config.max_steps or system.evaluation_max_steps()
    plant = system.evaluation_world(config.dynamics)(scene, config.seed)
    ran_in = plant.describe()  # the world and sensors: two versions' "mujoco" need not be the same simulator
    start = time.perf_counter()
    try:
        result = rollout(system, controller, starts, scene, max_steps, config.device, plant=plant)
    finally:
        plant.close()
    metrics = {"scene": case.name, "source": case.source, **_rates(result.outcome, result.min_margin,
                                                                    result.distance),
               "seconds": time.perf_counter() - start, "ran_in": ran_in}
    metrics["per_start"] = [{"scene": case.name, "start": [float(v) for v in s], "outcome": o, "steps": int(k),
                             "min_margin_m": float(m), "distance_m": float(d)}
                            for s, o, k, m, d in zip(starts, result.outcome, result.steps, result.min_margin,
                                                     result.distance, strict=True)]
    if isinstance(controller, PredictiveSafetyFilter):
        metrics["overrides"], metrics["decisions"] = controller.overrides, controller.decisions
    return metrics, result


def checkpoint_metrics(evaluated: list[tuple[dict, object]]) -> tuple[dict, list]:
    """Every case of one checkpoint, as ``evaluate_case`` gave them: totals over all starts plus per-scene rates."""
    per_scene = [metrics for metrics, _ in evaluated]
    results = [result for _, result in evaluated]
    per_start = [s for m in per_scene for s in m["per_start"]]
    totals = _rates([s["outcome"] for s in per_start], np.array([s["min_margin_m"] for s in per_start]),
                    np.array([s["distance_m"] for s in per_start]))
    out = {**totals, "seconds": sum(m["seconds"] for m in per_scene), "per_start": per_start,
           "per_scene": [{k: v for k, v in m.items() if k not in ("per_start", "overrides", "decisions")}
                         for m in per_scene]}
    if "overrides" in per_scene[0]:
        out["safety_filter_override_rate"] = sum(m["overrides"] for m in per_scene) / max(
            sum(m["decisions"] for m in per_scene), 1)
    return out, results


def run(config: EvalConfig) -> Path:
    from pipelines.train import checkpoints

    cases = evaluation_cases(config)
    ckpts = [None] if config.policy == "expert" else checkpoints(Path(config.policy))
    with staged_output(config.out_dir, overwrite=config.overwrite, inputs=config.inputs) as stage:
        jobs = [(config, case, ckpt) for ckpt in ckpts for case in cases]  # checkpoint-major: the result's order
        evaluated: list[tuple[dict, object]] = []
        with progress_bar(f"eval {config.system}", len(jobs), "checkpoint x scene") as advance:

            def take(_, result) -> None:
                evaluated.append(result)
                advance(1)

            if config.cluster.enabled:
                from safegil_data.distributed import map_on_cluster

                map_on_cluster(config.cluster, evaluate_case, jobs, on_result=take)
            else:
                for i, job in enumerate(jobs):
                    take(i, evaluate_case(*job))
        per_checkpoint = []
        for k, ckpt in enumerate(ckpts):
            metrics, results = checkpoint_metrics(evaluated[k * len(cases):(k + 1) * len(cases)])
            metrics.update(checkpoint_provenance(ckpt))
            if metrics.get("method"):  # what the report calls it, so that it needs no method's code to know
                info = method_info(metrics["method"])
                metrics.update(method_label=info.label, method_order=info.order)
            per_checkpoint.append((metrics, results))
        summary = {k: float(np.mean([m[k] for m, _ in per_checkpoint])) for k in RATES}
        first_system = cases[0].system
        report = {**summary, "n_episodes": sum(len(c.starts) for c in cases), "n_checkpoints": len(per_checkpoint),
                  "n_scenes": len(cases), "evaluation": evaluation_label(config, cases),
                  "primary_metric": first_system.primary_metric,
                  "checkpoints": [m for m, _ in per_checkpoint], "config": to_jsonable(config),
                  "scenes": [{"name": c.name, "source": c.source} for c in cases],
                  "scene_path": cases[0].source, "system": config.system, "policy": config.policy,
                  "system_config": first_system.describe()}
        if "safety_filter_override_rate" in per_checkpoint[0][0]:
            report["safety_filter_override_rate"] = float(np.mean([m["safety_filter_override_rate"]
                                                                   for m, _ in per_checkpoint]))
        report["per_start"] = per_checkpoint[0][0]["per_start"]
        (stage / "scenes").mkdir()
        for i, case in enumerate(cases):  # numbered: names come from the files and need not be unique or safe
            safe = re.sub(r"[^A-Za-z0-9._-]+", "_", case.name).strip("._") or "scene"
            save_scene(case.scene, stage / "scenes" / f"{i:03d}_{safe}.json")
        if len(cases) == 1:
            save_scene(cases[0].scene, stage / "scene.json")
        first = per_checkpoint[0]
        panels = [(c.scene, c.system.outlines(), [s[:, :2] for s in r.states], r.outcome, c.name)
                  for c, r in list(zip(cases, first[1], strict=True))[:ROLLOUT_PANELS]]
        plot_rollouts(stage / "rollouts.png", panels, title=f"{config.system}: {first[0]['checkpoint']}")
        if config.record:
            _record(stage / "eval.rrd", cases, first[1], recording_id(config))
        write_json(stage / "metrics.json", report)  # last: its presence marks a finished run
    return config.out_dir


ROLLOUT_PANELS = 6  # scenes drawn in rollouts.png (all are in metrics.json and the recording)


def recording_id(config: EvalConfig) -> str:
    """Unique per artifact, stable per content: two evaluations open side by side in Rerun do not merge."""
    import hashlib

    resolved = json.dumps(to_jsonable(config) | {"out_dir": None, "overwrite": None, "cluster": None,
                                                 "policy": str(Path(config.policy).resolve())
                                                 if config.policy != "expert" else "expert"}, sort_keys=True)
    return f"eval-{config.out_dir.name}-{hashlib.sha256(resolved.encode()).hexdigest()[:12]}"


def _record(path: Path, cases: list[EvalCase], results: list, recording: str) -> None:
    from safegil_data.recording import CollectionRecorder

    recorder = CollectionRecorder(path, recording, cases[0].system.control_names,
                                  model_view=cases[0].system.has_model_view)
    try:
        index = 0
        for case, result in zip(cases, results, strict=True):
            system, scene = case.system, case.scene
            for states, obs, actions, outcome in zip(result.states, result.observations, result.actions,
                                                     result.outcome, strict=True):
                x = torch.from_numpy(states[:-1])
                rays = system.ray_angles(x).numpy()
                zeros = np.zeros_like(actions)
                margin = system.margin(x[None], SceneBatch.from_scenes([scene]))[0].numpy()
                recorder.add_episode(index, scene, system.dt, states[:-1], margin, zeros, actions, rays,
                                     obs[:, : rays.shape[1]], np.zeros((len(actions), 2), np.float32), outcome,
                                     outlines=system.outlines(), extras=system.recording_extras(states[:-1]))
                index += 1
    finally:
        recorder.close()


@one_line_errors
def eval_command(
    out: Annotated[Path, typer.Option("--out", help="Output directory (metrics.json, rollouts.png, eval.rrd).")],
    policy: Annotated[str | None, typer.Option(help="Checkpoint (pretrained_model dir or `safegil train` output) "
                                                    "or expert.", show_default=False)] = None,
    system: Annotated[str | None, typer.Option(help=f"System: {', '.join(system_names(tasks_only=True))}.",
                                               show_default=False)] = None,
    config: Annotated[Path | None, typer.Option(help="Run again the evaluation a metrics.json (or the directory "
                                                     "holding it) records: the same metrics.",
                                                show_default=False)] = None,
    scene: Annotated[list[Path] | None, typer.Option(help="Test scene JSON (repeatable); default: the shipped "
                                                          "test scene.")] = None,
    scenes: Annotated[int, typer.Option("--scenes", help="Also N unseen scenes from the training distribution "
                                                          "(a suite; alone, only the suite).")] = 0,
    scene_seed: Annotated[int, typer.Option(help="Seed of the --scenes suite (never a collection's stream).")] = 0,
    track: Annotated[list[Path] | None, typer.Option(help="racecar: F1TENTH centerline CSV (repeatable); default: "
                                                          "the shipped training track.")] = None,
    laps: Annotated[int | None, typer.Option(help="racecar: laps to complete (default 2).")] = None,
    starts: Annotated[int, typer.Option(help="Starts per scene or track (paper: 100).")] = 100,
    max_steps: Annotated[int | None, typer.Option(help="Episode limit in steps; default: the preset.")] = None,
    dynamics: Annotated[str, typer.Option(help="model (the system's model, analytic sensors) or mujoco (the "
                                               "system's MuJoCo world: the 6-DoF quadrotor, else the model; "
                                               "MuJoCo's rangefinders and contacts).")] = "model",
    safety_filter: Annotated[bool, typer.Option(help="Predictive safety filter (Sec. IV-C).")] = False,
    filter_horizon: Annotated[int | None, typer.Option(help="Safety filter rollout, steps; default: the system's "
                                                            "(15; racecar 50).")] = None,
    filter_every: Annotated[int, typer.Option(help="Steps between the filter's predictions.")] = 1,
    seed: Annotated[int, typer.Option(help="Seed of the expert's samples (expert and safety filter).")] = 0,
    device: Annotated[str, typer.Option(help="auto, cpu or cuda (auto: cuda when torch sees a GPU).")] = "cpu",
    record: Annotated[bool, typer.Option(help="Write eval.rrd.")] = True,
    workers: Annotated[int, typer.Option(help="Spread (checkpoint, scene) evaluations over a local Ray cluster of "
                                              "this many workers (started and stopped here); 0 = one process.")] = 0,
    ray_address: Annotated[str | None, typer.Option(help="Use an existing Ray cluster instead: auto or host:port "
                                                         "(checkpoints must be on storage the workers see).")] = None,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing output directory.")] = False,
) -> None:
    """Closed-loop rollouts from N starts per scene: success, collision and timeout rates, margins, distance."""
    cluster = ClusterConfig(workers=workers, address=ray_address)
    if config is not None:
        check_replay_alone(eval_command, locals(), REPLAY_OPTIONS)
        recorded = {**recorded_config(config, "metrics.json", "eval"), "out_dir": out, "record": record,
                    "overwrite": overwrite, "cluster": cluster}
        try:
            replay = EvalConfig(**recorded)
        except TypeError as err:
            raise SafegilError(f"the recorded evaluation does not match this version's settings ({err})") from None
        _echo_summary(run(replay))
        return
    missing = [flag for flag, value in (("--policy", policy), ("--system", system)) if value is None]
    if missing:
        raise SafegilError(f"give {', '.join(missing)} (or --config FILE to run a recorded evaluation again)")
    path = run(EvalConfig(policy=policy, system=system, out_dir=out, scenes=tuple(scene or ()), suite=scenes,
                          scene_seed=scene_seed, tracks=tuple(track or ()), laps=laps, starts=starts,
                          max_steps=max_steps, dynamics=dynamics, safety_filter=safety_filter,
                          filter_horizon=filter_horizon, filter_every=filter_every, seed=seed, device=device,
                          record=record, overwrite=overwrite, cluster=cluster))
    _echo_summary(path)


def _echo_summary(path: Path) -> None:
    m = json.loads((path / "metrics.json").read_text())
    extra = f", filter overrides {m['safety_filter_override_rate']:.1%}" if "safety_filter_override_rate" in m else ""
    typer.echo(f"{m['policy']} on {m['system']}, {m['evaluation']} ({m['n_checkpoints']} checkpoint(s), "
               f"{m['n_episodes']} starts each): success {m['success_rate']:.1%}, collision {m['collision_rate']:.1%}, "
               f"timeout {m['timeout_rate']:.1%}, distance {m['mean_distance_m']:.1f} m{extra}")
    typer.echo(f"wrote {path}/metrics.json")
