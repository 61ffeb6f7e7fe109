"""Evaluation suites: unseen scenes on streams of their own, evaluated per scene, reported with the best seed."""

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from pipelines import report
from pipelines.cli import app
from safegil_data.collection import _EpisodeRandom, episode_seeds
from safegil_data.registry import make_system
from safegil_data.scenes import SceneBatch
from safegil_data.suites import suite_cases

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.mark.parametrize("name", ["quadrotor", "unicycle"])
def test_a_suite_is_fixed_by_its_seed_and_unlike_any_training_scene(name):
    system = make_system(name)
    a, b, other = (suite_cases(system, 8, seed, 5) for seed in (0, 0, 1))
    assert [s for s, _ in a] == [s for s, _ in b]
    assert all(np.array_equal(x, y) for (_, x), (_, y) in zip(a, b, strict=True))
    assert not {s.obstacles for s, _ in a} & {s.obstacles for s, _ in other}
    training = {system.sample_scene(_EpisodeRandom(e).numpy).obstacles for seed in (0, 1)
                for e in episode_seeds(seed, 200)}  # what collections with seeds 0 and 1 train on
    assert not {s.obstacles for s, _ in a + other} & training
    for scene, starts in a:  # every suite start is outside the failure set
        assert starts.shape == (5, system.nx)
        assert (system.margin(torch.from_numpy(starts)[None], SceneBatch.from_scenes([scene]))[0] > 0).all()


def test_eval_over_a_suite_and_files_reports_per_scene_rates(tmp_path):
    result = invoke("eval", "--policy", "expert", "--system", "unicycle", "--scenes", "2", "--starts", "2",
                    "--max-steps", "5", "--no-record", "--out", tmp_path / "suite")
    assert result.exit_code == 0, result.output
    metrics = json.loads((tmp_path / "suite" / "metrics.json").read_text())
    assert metrics["evaluation"] == "suite of 2 scenes (seed 0)" and metrics["n_episodes"] == 4
    (ckpt,) = metrics["checkpoints"]
    assert [s["scene"] for s in ckpt["per_scene"]] == ["suite_0_000", "suite_0_001"]
    outcomes = [s["outcome"] for s in ckpt["per_start"]]
    assert ckpt["timeout_rate"] == outcomes.count("timeout") / 4 == np.mean([s["timeout_rate"]
                                                                             for s in ckpt["per_scene"]])
    assert sorted(p.name for p in (tmp_path / "suite" / "scenes").iterdir()) == ["000_suite_0_000.json",
                                                                                  "001_suite_0_001.json"]
    scene = tmp_path / "suite" / "scenes" / "001_suite_0_001.json"
    result = invoke("eval", "--policy", "expert", "--system", "unicycle", "--scene", scene, "--scene", scene,
                    "--scenes", "1", "--starts", "2", "--max-steps", "5", "--no-record", "--out", tmp_path / "files")
    assert result.exit_code == 0, result.output
    files = json.loads((tmp_path / "files" / "metrics.json").read_text())
    per_scene = files["checkpoints"][0]["per_scene"]
    assert [s["scene"] for s in per_scene] == ["suite_0_001", "suite_0_001", "suite_0_000"]
    assert per_scene[0]["timeout_rate"] == ckpt["per_scene"][1]["timeout_rate"]  # the same scene, the same result
    result = invoke("eval", "--policy", "expert", "--system", "racecar", "--scenes", "2", "--out", tmp_path / "r")
    assert result.exit_code == 2 and "drives on a track" in result.output


def _metrics(method, seed, success, collision, distance=1.0):
    return {"method": method, "demonstrations": 4, "train_seed": seed, "success_rate": success,
            "collision_rate": collision, "timeout_rate": 1 - success - collision, "mean_min_margin_m": 0.1,
            "mean_distance_m": distance}


def test_report_shows_mean_std_and_the_best_seed(tmp_path):
    runs = tmp_path / "runs"
    for name, evaluation, metric, checkpoints in (
            ("a", "suite of 2 scenes (seed 0)", "success_rate",
             [_metrics("none", 0, 0.2, 0.5), _metrics("none", 1, 0.6, 0.3), _metrics("none", 2, 0.6, 0.1)]),
            ("b", "test_centerline, 1 lap", "mean_distance_m",
             [_metrics("none", 0, 0, 1, distance=20.0), _metrics("none", 1, 0, 1, distance=60.0)])):
        (runs / name).mkdir(parents=True)
        (runs / name / "metrics.json").write_text(json.dumps({"system": "x", "evaluation": evaluation,
                                                              "primary_metric": metric, "config": {},
                                                              "checkpoints": checkpoints}))
    table = report.aggregate(report.collect_rows(runs))
    suite = next(r for r in table if r["evaluation"].startswith("suite"))
    assert suite["best"]["seed"] == 2 and suite["success_rate"]["mean"] == pytest.approx(1.4 / 3)
    track = next(r for r in table if r["evaluation"].startswith("test"))
    assert track["best"]["seed"] == 1
    text = report.markdown(table)
    assert "seed 2: 60 % succ., 10 % coll." in text and "seed 1: 60.0 m" in text


def test_report_names_a_malformed_metrics_file(tmp_path):
    (tmp_path / "runs" / "bad").mkdir(parents=True)
    (tmp_path / "runs" / "bad" / "metrics.json").write_text("{not json")
    result = invoke("report", "--runs", tmp_path / "runs", "--out", tmp_path / "rep")
    assert result.exit_code == 2 and "is not a metrics.json written by `safegil eval`" in result.output
    assert len(result.output.strip().splitlines()) == 1
