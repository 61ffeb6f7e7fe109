"""Stage `inspect`: what a researcher checks before training, one dataset or guided vs vanilla side by side."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from pipelines._cli import one_line_errors
from safegil_data.dataset_files import check_dataset, safegil_config
from safegil_data.errors import SafegilError
from safegil_data.outputs import check_not_overlapping, staged_output, write_json

NEAR_M = 0.2  # "near an obstacle": l(x) below this many meters


@dataclass(frozen=True)
class InspectConfig:
    datasets: tuple[Path, ...]  # one, or two to compare (e.g. guided then vanilla)
    out_dir: Path
    overwrite: bool = False

    def __post_init__(self) -> None:
        check_not_overlapping(self.out_dir, self.datasets)
        systems = []
        for root in self.datasets:
            check_dataset(root)
            config = safegil_config(root)
            if "config" not in config:
                raise SafegilError(f"{str(root)!r} has no safegil/config.json (its scenes, method and system): inspect "
                                   "reads datasets made by `safegil collect`; lerobot's editing tools drop that "
                                   "folder (`safegil edit` subsets and merges and keeps it)")
            systems.append(config["config"].get("system"))
        if len(set(systems)) > 1:
            raise SafegilError(f"cannot compare datasets of different systems: {str(self.datasets[0])!r} is "
                               f"{systems[0]!r}, {str(self.datasets[1])!r} is {systems[1]!r}")


def _load(root: Path) -> dict:
    from safegil_data.dataset import read_episode_metadata, read_frames
    from safegil_data.registry import system_class, system_names

    info, config = check_dataset(root), safegil_config(root)
    frames = read_frames(root)
    episodes = read_episode_metadata(root)
    state_names = info["features"]["observation.environment_state"]["names"]
    system_name = config.get("config", {}).get("system")
    forward_name = getattr(system_class(system_name), "forward_speed_state", None) \
        if system_name in system_names() else None
    forward = state_names.index(forward_name) if forward_name in state_names else None
    state = np.stack(frames["observation.environment_state"].to_numpy())  # (F, nx)
    return {"root": root, "name": root.name, "config": config, "info": info, "episodes": episodes,
            "margin": frames["safety_margin"].to_numpy().astype(np.float64), "state": state,
            "forward": None if forward is None else state[:, forward],
            "episode_index": frames["episode_index"].to_numpy(), "outlines": _outlines(config),
            "disturbance": np.stack(frames["disturbance"].to_numpy())}


def _outlines(config: dict) -> list[np.ndarray]:
    """A racing dataset's track edges, when its track file is still where it was collected from."""
    track = config.get("system", {}).get("track")
    if not track or not Path(track).is_file():
        return []
    from safegil_data.tracks import load_track

    return load_track(track).outlines()


def _stats(data: dict) -> dict:
    margin, forward = data["margin"], data["forward"]
    terminations = data["episodes"]["termination"].value_counts().to_dict()
    per_episode_min = data["episodes"]["min_safety_margin_m"].to_numpy()
    out = {
        "dataset": str(data["root"]), "method": data["config"].get("config", {}).get("method"),
        "system": data["info"].get("robot_type"), "episodes": len(data["episodes"]), "frames": len(margin),
        "terminations": {k: int(terminations.get(k, 0)) for k in ("success", "collision", "timeout")},
        "safety_margin_m": {"mean": float(margin.mean()), "min": float(margin.min()),
                            "quantiles": {q: float(np.quantile(margin, float(q))) for q in ("0.01", "0.1", "0.5")}},
        "fraction_frames_near_obstacle": float(np.mean(margin < NEAR_M)), "near_threshold_m": NEAR_M,
        "mean_episode_min_margin_m": float(per_episode_min.mean()),
        "mean_abs_disturbance": [float(v) for v in np.abs(data["disturbance"]).mean(axis=0)],
    }
    if forward is not None:
        negative = forward[forward < 0]
        out["negative_forward_velocity"] = {"fraction_frames": float(np.mean(forward < 0)),
                                            "mean_m_s": float(negative.mean()) if len(negative) else 0.0,
                                            "min_m_s": float(negative.min()) if len(negative) else 0.0}
    return out


def _plot(path: Path, datasets: list[dict]) -> None:
    from safegil_data.pyplot import pyplot

    plt = pyplot()
    colors = ["tab:orange", "tab:gray", "tab:blue", "tab:green"]
    fig, axes = plt.subplots(2, 3, figsize=(15, 8), constrained_layout=True)
    hi = max(np.quantile(d["margin"], 0.99) for d in datasets)
    bins = np.linspace(min(d["margin"].min() for d in datasets), hi, 50)
    for d, c in zip(datasets, colors, strict=False):
        label = f"{d['name']} ({d['config'].get('config', {}).get('method', '?')})"
        axes[0, 0].hist(d["margin"], bins=bins, density=True, alpha=0.55, color=c, label=label)
        axes[0, 1].hist(d["episodes"]["min_safety_margin_m"], bins=20, alpha=0.55, color=c, label=label)
        if d["forward"] is not None:
            neg = d["forward"][d["forward"] < 0]
            axes[0, 2].hist(neg, bins=np.linspace(min(-0.05, d["forward"].min()), 0, 30), alpha=0.55, color=c,
                            label=f"{label}: {len(neg) / len(d['forward']):.1%} of frames")
    axes[0, 0].axvline(NEAR_M, color="k", lw=1, ls="--")
    axes[0, 0].set(title="safety margin l(x) over all frames", xlabel="l(x) (m)", ylabel="density")
    axes[0, 1].set(title="closest approach per episode", xlabel="min l(x) (m)", ylabel="episodes")
    axes[0, 2].set(title="negative forward velocity (paper Fig. 6a)", xlabel="forward velocity (m/s)",
                   ylabel="frames")
    for ax in axes[0]:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    # Episode i of two datasets made with the same seed shares its scene and start: overlay them.
    for i, ax in enumerate(axes[1]):
        if i >= len(datasets[0]["episodes"]):
            ax.axis("off")
            continue
        for d, c in zip(datasets, colors, strict=False):
            rows = d["episode_index"] == i
            if rows.any():
                ax.plot(d["state"][rows, 0], d["state"][rows, 1], color=c, lw=1.5)
        for outline in datasets[0]["outlines"]:
            ax.plot(outline[:, 0], outline[:, 1], color="0.4", lw=0.8)
        for obstacle in datasets[0]["episodes"]["obstacles"][i]:
            ax.add_patch(plt.Circle(obstacle[:2], obstacle[2], color="0.6", alpha=0.6))
        ax.set(title=f"episode {i}", xlabel="x (m)", ylabel="y (m)")
        ax.set_aspect("equal")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(config: InspectConfig) -> Path:
    datasets = [_load(Path(p)) for p in config.datasets]
    stats = [_stats(d) for d in datasets]
    with staged_output(config.out_dir, overwrite=config.overwrite, inputs=config.datasets) as stage:
        write_json(stage / "inspect.json", {"datasets": stats})
        _plot(stage / "inspect.png", datasets)
    return config.out_dir


@one_line_errors
def inspect_command(
    dataset: Annotated[Path, typer.Argument(help="A dataset made by `safegil collect`.")],
    against: Annotated[Path | None, typer.Option(help="A second dataset to compare with (e.g. the vanilla one).")
                       ] = None,
    out: Annotated[Path | None, typer.Option(help="Output directory; default <dataset>_inspect beside it.")
                   ] = None,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing output directory.")] = False,
) -> None:
    """Histogram of l(x), frames within 0.2 m, negative forward velocity, terminations: a PNG and a JSON."""
    roots = (dataset,) if against is None else (dataset, against)
    out = out or dataset.with_name(f"{dataset.name}_inspect")
    path = run(InspectConfig(datasets=roots, out_dir=out, overwrite=overwrite))
    for s in json.loads((path / "inspect.json").read_text())["datasets"]:
        neg = s.get("negative_forward_velocity", {}).get("fraction_frames", 0.0)
        typer.echo(f"{s['dataset']}: {s['episodes']} episodes, {s['frames']:,} frames, {s['terminations']}; "
                   f"{s['fraction_frames_near_obstacle']:.1%} of frames within {NEAR_M} m, mean closest approach "
                   f"{s['mean_episode_min_margin_m']:.3f} m, {neg:.1%} frames with negative forward velocity")
    typer.echo(f"wrote {path}/inspect.json and inspect.png")
