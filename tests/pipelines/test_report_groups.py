"""The report's groups: one method collected at several disturbance bounds (the paper's Table I) stays apart."""

import json

import pytest

from pipelines import report


def write_eval(path, checkpoints):
    path.mkdir(parents=True)
    rows = [{"method": m, "method_label": label, "method_order": order, "demonstrations": 80, "train_seed": seed,
             "d_bar_max_fraction": d_bar, "success_rate": success, "collision_rate": 1 - success, "timeout_rate": 0.0,
             "mean_min_margin_m": 0.1, "mean_distance_m": 10.0}
            for m, label, order, seed, d_bar, success in checkpoints]
    (path / "metrics.json").write_text(json.dumps({"system": "quadruped", "evaluation": "quadruped_test",
                                                   "config": {"starts": 20}, "checkpoints": rows}))


def test_one_method_at_several_bounds_is_one_row_per_bound_and_says_which(tmp_path):
    safegil = ("mpc-safegil", "MPC-SafeGIL", 2)
    write_eval(tmp_path / "d03", [(*safegil, 0, 0.3, 0.4), (*safegil, 1, 0.3, 0.6)])
    write_eval(tmp_path / "d07", [(*safegil, 0, 0.7, 0.8), (*safegil, 1, 0.7, 1.0)])
    write_eval(tmp_path / "bc", [("none", "BC", 1, 0, 0.7, 0.2)])
    table = report.aggregate(report.collect_rows(tmp_path))
    by_label = {row["label"]: row for row in table}
    assert set(by_label) == {"BC", "MPC-SafeGIL (d̄ = 0.3 ū)", "MPC-SafeGIL (d̄ = 0.7 ū)"}  # BC has one bound
    assert by_label["MPC-SafeGIL (d̄ = 0.3 ū)"]["success_rate"]["mean"] == pytest.approx(0.5)
    assert by_label["MPC-SafeGIL (d̄ = 0.7 ū)"]["success_rate"]["mean"] == pytest.approx(0.9)
    assert "MPC-SafeGIL (d̄ = 0.3 ū)" in report.markdown(table)


def test_one_bound_per_method_keeps_the_plain_label(tmp_path):
    write_eval(tmp_path / "a", [("mpc-safegil", "MPC-SafeGIL", 2, 0, 0.7, 0.8), ("none", "BC", 1, 0, 0.7, 0.2)])
    assert {row["label"] for row in report.aggregate(report.collect_rows(tmp_path))} == {"BC", "MPC-SafeGIL"}


def test_a_report_of_chosen_runs_reads_each_run_once(tmp_path):
    safegil, bc = ("mpc-safegil", "MPC-SafeGIL", 2), ("none", "BC", 1)
    write_eval(tmp_path / "runs" / "safegil-80", [(*safegil, 0, 0.7, 0.8), (*safegil, 1, 0.7, 1.0)])
    write_eval(tmp_path / "runs" / "none-80", [(*bc, 0, 0.7, 0.2)])
    write_eval(tmp_path / "runs" / "safegil-d0.3-80", [(*safegil, 0, 0.3, 0.4)])
    chosen = report.run(report.ReportConfig(runs=(tmp_path / "runs" / "safegil-80", tmp_path / "runs" / "none-80",
                                                  tmp_path / "runs" / "none-80"), out_dir=tmp_path / "chosen"))
    saved = json.loads((chosen / "report.json").read_text())
    assert len(saved["rows"]) == 3 and {g["label"] for g in saved["groups"]} == {"BC", "MPC-SafeGIL"}
    assert saved["config"]["runs"] == [str(tmp_path / "runs" / n) for n in ("safegil-80", "none-80", "none-80")]
    everything = report.run(report.ReportConfig(runs=tmp_path / "runs", out_dir=tmp_path / "all"))
    assert len(json.loads((everything / "report.json").read_text())["rows"]) == 4
