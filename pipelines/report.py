"""Stage `report`: aggregate eval metrics over methods x demonstrations x seeds into tables and plots."""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from pipelines._cli import one_line_errors
from safegil_data.errors import SafegilError
from safegil_data.methods import method_info
from safegil_data.outputs import check_not_overlapping, staged_output, to_jsonable, write_json

METRICS = ("success_rate", "collision_rate", "timeout_rate", "mean_min_margin_m", "mean_distance_m")


# (label, order) per method as the evaluations stored them: reading them back spares the report importing every
# method's implementation (torch) just for its name; older metrics.json without them fall back to the registry.
_STORED: dict[str, tuple[str, int]] = {}


def _label(method: str) -> str:
    return _STORED[method][0] if method in _STORED else method_info(method).label


def _order(method: str) -> int:
    return _STORED[method][1] if method in _STORED else method_info(method).order


@dataclass(frozen=True)
class ReportConfig:
    # directories searched recursively for eval metrics.json files (one path: one directory), read together: a
    # figure of chosen runs is the report of those runs (one `--runs` per directory)
    runs: tuple[Path, ...] | Path
    out_dir: Path
    overwrite: bool = False

    def __post_init__(self) -> None:
        runs = (self.runs,) if isinstance(self.runs, str | Path) else tuple(self.runs)
        if not runs:
            raise SafegilError("give at least one --runs directory")
        object.__setattr__(self, "runs", tuple(Path(r) for r in runs))
        object.__setattr__(self, "out_dir", Path(self.out_dir))
        check_not_overlapping(self.out_dir, list(self.runs))


def collect_rows(runs: Path) -> list[dict]:
    # finished runs only: staging areas of running or killed evals are hidden directories
    files = sorted(p for p in runs.rglob("metrics.json")
                   if not any(part.startswith(".") for part in p.relative_to(runs).parent.parts))
    if not files:
        raise SafegilError(f"no metrics.json under {str(runs)!r}; run `safegil eval ... --out` into it first")
    rows = []
    for path in files:
        try:
            report = json.loads(path.read_text())
            config = report.get("config", {})
            for ckpt in report["checkpoints"]:
                if ckpt.get("method") and ckpt.get("method_label") is not None:
                    _STORED[ckpt["method"]] = (str(ckpt["method_label"]), int(ckpt["method_order"]))
                rows.append({"system": report["system"], "evaluation": _evaluation(report),
                             "protocol": _protocol(config),
                             "primary_metric": report.get("primary_metric", "success_rate"),
                             "dynamics": config.get("dynamics", "model"),
                             "safety_filter": bool(config.get("safety_filter", False)),
                             "method": ckpt.get("method") or "?", "demonstrations": ckpt.get("demonstrations"),
                             "d_bar_max_fraction": ckpt.get("d_bar_max_fraction"),
                             "seed": ckpt.get("train_seed"), "source": str(path.parent),
                             **{k: float(ckpt[k]) for k in METRICS}})
        except (ValueError, KeyError, TypeError, AttributeError) as err:
            raise SafegilError(f"{str(path)!r} is not a metrics.json written by `safegil eval` ({err!r})") from None
    return rows


def _evaluation(report: dict) -> str:
    """What a run was evaluated on (older metrics.json: the scene file, or the track and laps)."""
    if "evaluation" in report:
        return report["evaluation"]
    described = report.get("system_config", {})
    if "track" in described:
        laps = described["laps"]
        return f"{Path(described['track']).stem.removesuffix('_centerline')}, {laps} lap{'s' if laps > 1 else ''}"
    return Path(report.get("scene_path", "scene")).stem


def _protocol(config: dict) -> str:
    """The settings that make two evaluations of the same scenes incomparable: starts, timeout, filter."""
    parts = [f"{config.get('starts', '?')} starts"]
    if config.get("max_steps"):
        parts.append(f"<= {config['max_steps']} steps")
    if config.get("safety_filter"):
        parts.append(f"filter H={config.get('filter_horizon') or 'preset'} every {config.get('filter_every', 1)}")
    return ", ".join(parts)


def _best(members: list[dict]) -> dict:
    """The paper's "best policy" of a method (Table II): the highest primary metric, fewer collisions on ties."""
    key = members[0]["primary_metric"]
    best = max(members, key=lambda m: (m[key], -m["collision_rate"]))
    return {"seed": best["seed"], "metric": key, **{k: best[k] for k in METRICS}}


def aggregate(rows: list[dict]) -> list[dict]:
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        groups[(r["system"], r["evaluation"], r["protocol"], r["dynamics"], r["safety_filter"], r["method"],
                r["demonstrations"], r.get("d_bar_max_fraction"))].append(r)
    protocols: dict[tuple, set] = defaultdict(set)
    d_bars: dict[tuple, set] = defaultdict(set)
    for r in rows:
        protocols[(r["system"], r["evaluation"])].add(r["protocol"])
        d_bars[(r["system"], r["evaluation"], r["method"])].add(r.get("d_bar_max_fraction"))
    out = []
    for (system, evaluation, protocol, dynamics, safety_filter, method, demos, d_bar), members in groups.items():
        label = _label(method)
        if len(d_bars[(system, evaluation, method)]) > 1:  # one method at several bounds (Table I): say which
            label += f" (d̄ = {d_bar:g} ū)" if d_bar is not None else " (d̄ ?)"
        if len(protocols[(system, evaluation)]) > 1:  # the same scenes under different settings: say which
            evaluation = f"{evaluation} ({protocol})"
        row = {"system": system, "evaluation": evaluation, "dynamics": dynamics, "safety_filter": safety_filter,
               "method": method, "label": label, "d_bar_max_fraction": d_bar, "demonstrations": demos,
               "n_seeds": len(members),
               "primary_metric": members[0]["primary_metric"], "best": _best(members)}
        for k in METRICS:
            values = np.array([m[k] for m in members], float)
            row[k] = {"mean": float(values.mean()), "std": float(values.std(ddof=0))}
        out.append(row)
    return sorted(out, key=lambda r: (r["system"], r["evaluation"], r["dynamics"], r["safety_filter"],
                                      r["demonstrations"] or 0, _order(r["method"]), r["d_bar_max_fraction"] or 0))


def markdown(table: list[dict]) -> str:
    lines = ["| system | evaluated on | dynamics | filter | method | demos | seeds | success | collision | timeout | "
             "min margin (m) | distance (m) | best seed |",
             "|---|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---|"]

    def pm(row, key, pct=True):
        m, s = row[key]["mean"], row[key]["std"]
        return f"{100 * m:.1f} ± {100 * s:.1f} %" if pct else f"{m:.3f} ± {s:.3f}"

    def best(row):
        b = row["best"]
        if row["n_seeds"] < 2:
            return "-"
        if b["metric"] == "mean_distance_m":
            return f"seed {b['seed']}: {b['mean_distance_m']:.1f} m, {100 * b['collision_rate']:.0f} % coll."
        return f"seed {b['seed']}: {100 * b['success_rate']:.0f} % succ., {100 * b['collision_rate']:.0f} % coll."

    for r in table:
        flt = "yes" if r["safety_filter"] else "no"
        lines.append(f"| {r['system']} | {r['evaluation']} | {r['dynamics']} | {flt} | "
                     f"{r['label']} | {r['demonstrations'] or '-'} | {r['n_seeds']} | "
                     f"{pm(r, 'success_rate')} | {pm(r, 'collision_rate')} | {pm(r, 'timeout_rate')} | "
                     f"{pm(r, 'mean_min_margin_m', pct=False)} | {r['mean_distance_m']['mean']:.1f} ± "
                     f"{r['mean_distance_m']['std']:.1f} | {best(r)} |")
    return "\n".join(lines)


def plot(path: Path, table: list[dict]) -> None:
    from safegil_data.pyplot import pyplot

    plt = pyplot()
    settings = sorted({(r["system"], r["evaluation"], r["dynamics"], r["safety_filter"]) for r in table})
    fig, axes = plt.subplots(len(settings), 2, figsize=(11, 4 * len(settings)), squeeze=False,
                             constrained_layout=True)
    for (system, evaluation, dynamics, flt), ax_row in zip(settings, axes, strict=True):
        rows = [r for r in table if (r["system"], r["evaluation"], r["dynamics"], r["safety_filter"])
                == (system, evaluation, dynamics, flt)]
        counts = sorted({r["demonstrations"] for r in rows if r["demonstrations"] is not None})
        methods = sorted({(_order(r["method"]), r["label"]) for r in rows if r["demonstrations"] is not None})
        methods = [label for _, label in methods]
        keys = ("collision_rate", rows[0]["primary_metric"])  # racing: distance (Fig. 6-7); others: success
        for ax, key in zip(ax_row, keys, strict=True):
            title = {"collision_rate": "collision rate", "success_rate": "success rate",
                     "mean_distance_m": "distance travelled (m)"}[key]
            if len(counts) == 1:  # one data size: bars per method
                bars = [next(r for r in rows if r["label"] == m and r["demonstrations"] is not None) for m in methods]
                ax.bar(methods, [b[key]["mean"] for b in bars],
                       yerr=[b[key]["std"] for b in bars], capsize=4, color="tab:gray")
                ax.set_xlabel(f"method ({counts[0]} demonstrations, mean ± std over seeds)")
            else:
                for label in methods:
                    pts = sorted((r["demonstrations"], r[key]["mean"], r[key]["std"]) for r in rows
                                 if r["label"] == label and r["demonstrations"] is not None)
                    d, m, sd = map(np.array, zip(*pts, strict=True))
                    ax.errorbar(d, m, yerr=sd, marker="o", capsize=3, label=label)
                ax.set_xlabel("demonstrations")
            for r in rows:
                if r["demonstrations"] is None:
                    ax.axhline(r[key]["mean"], color="r", ls="--", lw=1, label=r["label"])
            ax.set(title=f"{system}, {evaluation} ({dynamics}{', filter' if flt else ''}): {title}", ylabel=title)
            if key != "mean_distance_m":
                ax.set_ylim(-0.05, 1.05)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(config: ReportConfig) -> Path:
    rows, seen = [], set()
    for runs in config.runs:
        for row in collect_rows(runs):
            if (Path(row["source"]).resolve(), row["seed"], row["method"]) not in seen:  # a run under two --runs
                seen.add((Path(row["source"]).resolve(), row["seed"], row["method"]))
                rows.append(row)
    table = aggregate(rows)
    with staged_output(config.out_dir, overwrite=config.overwrite, inputs=list(config.runs)) as stage:
        write_json(stage / "report.json", {"groups": table, "rows": rows, "config": to_jsonable(config)})
        (stage / "report.md").write_text(
            "# safegil report\n\nMean ± std over training seeds. Best seed: the seed with the highest success rate "
            "(racing: distance) on that evaluation, fewer collisions on ties; it is selected on the evaluation it "
            "reports, as the paper's Table II reports each method's best policy.\n\n" + markdown(table) + "\n")
        plot(stage / "report.png", table)
    return config.out_dir


@one_line_errors
def report_command(
    runs: Annotated[list[Path], typer.Option(help="Directory with `safegil eval` outputs (searched recursively); "
                                                  "give it several times to report those runs together.")],
    out: Annotated[Path, typer.Option("--out", help="Output directory (report.md, report.json, report.png).")],
    overwrite: Annotated[bool, typer.Option(help="Replace an existing output directory.")] = False,
) -> None:
    """Markdown table (mean ± std over seeds, best seed) and plots of collision and success rates."""
    path = run(ReportConfig(runs=tuple(runs), out_dir=out, overwrite=overwrite))
    typer.echo((path / "report.md").read_text())
    typer.echo(f"wrote {path}/report.md, report.json, report.png")
