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
from safegil_data.outputs import staged_output, write_json

METRICS = ("success_rate", "collision_rate", "timeout_rate", "mean_min_margin_m", "mean_distance_m")
ORDER = {"expert": 0, "none": 1, "mpc-safegil": 2, "gaussian": 3, "uniform": 4, "dagger": 5}
LABEL = {"none": "BC", "mpc-safegil": "MPC-SafeGIL", "gaussian": "Gaussian", "uniform": "Uniform",
         "dagger": "DAgger", "expert": "expert"}


@dataclass(frozen=True)
class ReportConfig:
    runs: Path  # a directory searched recursively for eval metrics.json files
    out_dir: Path
    overwrite: bool = False


def collect_rows(runs: Path) -> list[dict]:
    files = sorted(runs.rglob("metrics.json"))
    if not files:
        raise SafegilError(f"no metrics.json under {str(runs)!r}; run `safegil eval ... --out` into it first")
    rows = []
    for path in files:
        report = json.loads(path.read_text())
        config = report.get("config", {})
        for ckpt in report["checkpoints"]:
            rows.append({"system": _setting(report), "dynamics": config.get("dynamics", "model"),
                         "safety_filter": bool(config.get("safety_filter", False)),
                         "method": ckpt.get("method") or "?", "demonstrations": ckpt.get("demonstrations"),
                         "seed": ckpt.get("train_seed"), "source": str(path.parent),
                         **{k: ckpt[k] for k in METRICS}})
    return rows


def _setting(report: dict) -> str:
    """The system, with the track and laps for the racecar (its training and unseen tracks are separate rows)."""
    described = report.get("system_config", {})
    if "track" not in described:
        return report["system"]
    return f"{report['system']} ({Path(described['track']).stem.removesuffix('_centerline')}, {described['laps']} lap" \
        f"{'s' if described['laps'] > 1 else ''})"


def aggregate(rows: list[dict]) -> list[dict]:
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        groups[(r["system"], r["dynamics"], r["safety_filter"], r["method"], r["demonstrations"])].append(r)
    out = []
    for (system, dynamics, safety_filter, method, demos), members in groups.items():
        row = {"system": system, "dynamics": dynamics, "safety_filter": safety_filter, "method": method,
               "demonstrations": demos, "n_seeds": len(members)}
        for k in METRICS:
            values = np.array([m[k] for m in members], float)
            row[k] = {"mean": float(values.mean()), "std": float(values.std(ddof=0))}
        out.append(row)
    return sorted(out, key=lambda r: (r["system"], r["dynamics"], r["safety_filter"], r["demonstrations"] or 0,
                                      ORDER.get(r["method"], 9)))


def markdown(table: list[dict]) -> str:
    lines = ["| system | dynamics | filter | method | demos | seeds | success | collision | timeout | "
             "min margin (m) | distance (m) |", "|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|"]

    def pm(row, key, pct=True):
        m, s = row[key]["mean"], row[key]["std"]
        return f"{100 * m:.1f} ± {100 * s:.1f} %" if pct else f"{m:.3f} ± {s:.3f}"

    for r in table:
        lines.append(f"| {r['system']} | {r['dynamics']} | {'yes' if r['safety_filter'] else 'no'} | "
                     f"{LABEL.get(r['method'], r['method'])} | {r['demonstrations'] or '-'} | {r['n_seeds']} | "
                     f"{pm(r, 'success_rate')} | {pm(r, 'collision_rate')} | {pm(r, 'timeout_rate')} | "
                     f"{pm(r, 'mean_min_margin_m', pct=False)} | {r['mean_distance_m']['mean']:.1f} ± "
                     f"{r['mean_distance_m']['std']:.1f} |")
    return "\n".join(lines)


def plot(path: Path, table: list[dict]) -> None:
    from safegil_data.figures import _pyplot

    plt = _pyplot()
    settings = sorted({(r["system"], r["dynamics"], r["safety_filter"]) for r in table})
    fig, axes = plt.subplots(len(settings), 2, figsize=(11, 4 * len(settings)), squeeze=False,
                             constrained_layout=True)
    for (system, dynamics, flt), ax_row in zip(settings, axes, strict=True):
        rows = [r for r in table if (r["system"], r["dynamics"], r["safety_filter"]) == (system, dynamics, flt)]
        counts = sorted({r["demonstrations"] for r in rows if r["demonstrations"] is not None})
        methods = sorted({r["method"] for r in rows if r["demonstrations"] is not None}, key=lambda m: ORDER.get(m, 9))
        # racing is scored by distance travelled (the paper's Fig. 6-7); the others by success
        keys = ("collision_rate", "mean_distance_m") if system.startswith("racecar") else \
            ("collision_rate", "success_rate")
        for ax, key in zip(ax_row, keys, strict=True):
            title = {"collision_rate": "collision rate", "success_rate": "success rate",
                     "mean_distance_m": "distance travelled (m)"}[key]
            if len(counts) == 1:  # one data size: bars per method
                bars = [next(r for r in rows if r["method"] == m and r["demonstrations"] is not None) for m in methods]
                ax.bar([LABEL.get(m, m) for m in methods], [b[key]["mean"] for b in bars],
                       yerr=[b[key]["std"] for b in bars], capsize=4, color="tab:gray")
                ax.set_xlabel(f"method ({counts[0]} demonstrations, mean ± std over seeds)")
            else:
                for method in methods:
                    pts = sorted((r["demonstrations"], r[key]["mean"], r[key]["std"]) for r in rows
                                 if r["method"] == method and r["demonstrations"] is not None)
                    d, m, sd = map(np.array, zip(*pts, strict=True))
                    ax.errorbar(d, m, yerr=sd, marker="o", capsize=3, label=LABEL.get(method, method))
                ax.set_xlabel("demonstrations")
            for r in rows:
                if r["demonstrations"] is None:
                    ax.axhline(r[key]["mean"], color="r", ls="--", lw=1, label=LABEL.get(r["method"], r["method"]))
            ax.set(title=f"{system} ({dynamics}{', filter' if flt else ''}): {title}", ylabel=title)
            if key != "mean_distance_m":
                ax.set_ylim(-0.05, 1.05)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(config: ReportConfig) -> Path:
    rows = collect_rows(config.runs)
    table = aggregate(rows)
    with staged_output(config.out_dir, overwrite=config.overwrite) as stage:
        write_json(stage / "report.json", {"groups": table, "rows": rows})
        (stage / "report.md").write_text("# safegil report\n\nMean ± std over training seeds.\n\n"
                                         + markdown(table) + "\n")
        plot(stage / "report.png", table)
    return config.out_dir


@one_line_errors
def report_command(
    runs: Annotated[Path, typer.Option(help="Directory with `safegil eval` outputs (searched recursively).")],
    out: Annotated[Path, typer.Option("--out", help="Output directory (report.md, report.json, report.png).")],
    overwrite: Annotated[bool, typer.Option(help="Replace an existing output directory.")] = False,
) -> None:
    """Markdown table (mean ± std over seeds) and plots of collision and success rate vs demonstrations."""
    path = run(ReportConfig(runs=runs, out_dir=out, overwrite=overwrite))
    typer.echo((path / "report.md").read_text())
    typer.echo(f"wrote {path}/report.md, report.json, report.png")
