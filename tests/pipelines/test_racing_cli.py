"""The racing study's stages through the CLI: collect (DAgger included), train, eval on a track, report."""

import json

import pytest
from typer.testing import CliRunner

from pipelines.cli import app
from safegil_data.dataset import read_episode_metadata

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_expert_laps_the_unseen_track_and_reports_distance(tmp_path):
    from safegil_data.tracks import shipped_track

    result = invoke("eval", "--policy", "expert", "--system", "racecar", "--track", shipped_track("test"),
                    "--laps", "1", "--starts", "4", "--out", tmp_path / "expert")
    assert result.exit_code == 0, result.output
    metrics = json.loads((tmp_path / "expert" / "metrics.json").read_text())
    assert metrics["success_rate"] == 1.0 and metrics["collision_rate"] == 0.0
    assert 61 < metrics["mean_distance_m"] < 66  # one 62.3 m lap, the line a little off the centerline
    assert metrics["system_config"]["laps"] == 1 and metrics["system_config"]["track"].endswith("test_centerline.csv")
    assert (tmp_path / "expert" / "eval.rrd").stat().st_size > 0


@pytest.fixture(scope="module")
def dagger(tmp_path_factory):
    base = tmp_path_factory.mktemp("racing")
    result = invoke("collect", "--system", "racecar", "--method", "dagger", "--episodes", "2", "--rounds", "2",
                    "--max-steps", "30", "--dagger-steps", "5", "--out", base / "dagger")
    assert result.exit_code == 0, result.output
    return base


def test_dagger_collects_one_dataset_of_all_rounds(dagger):
    meta = read_episode_metadata(dagger / "dagger")
    assert meta["round"].tolist() == [0, 0, 1, 1] and meta["length"].tolist() == [30] * 4
    config = json.loads((dagger / "dagger" / "safegil" / "config.json").read_text())
    assert config["config"]["method"] == "dagger" and config["dagger"]["rounds"] == 2
    summary = json.loads((dagger / "dagger" / "safegil" / "summary.json").read_text())
    assert [r["episodes"] for r in summary["rounds"]] == [2, 4]
    assert not list(dagger.glob(".dagger*"))  # the intermediate learners' scratch is gone
    recording = (dagger / "dagger" / "safegil" / "recording.rrd").read_bytes()
    for entity in (b"world/track", b"world/trajectory", b"world/rays", b"world/disturbance"):  # paths are plain text
        assert entity in recording


def test_train_eval_in_mujoco_and_report(dagger):
    result = invoke("train", "--dataset", dagger / "dagger", "--out", dagger / "train", "--steps", "10",
                    "--batch-size", "16")
    assert result.exit_code == 0, result.output
    result = invoke("eval", "--policy", dagger / "train", "--system", "racecar", "--starts", "2", "--max-steps",
                    "40", "--dynamics", "mujoco", "--safety-filter", "--filter-every", "10", "--out",
                    dagger / "runs" / "dagger")
    assert result.exit_code == 0, result.output
    metrics = json.loads((dagger / "runs" / "dagger" / "metrics.json").read_text())
    assert metrics["checkpoints"][0]["method"] == "dagger" and "safety_filter_override_rate" in metrics
    assert metrics["checkpoints"][0]["demonstrations"] == 4  # 2 rounds of 2 episodes
    result = invoke("report", "--runs", dagger / "runs", "--out", dagger / "report")
    assert result.exit_code == 0, result.output
    table = (dagger / "report" / "report.md").read_text()
    assert "| racecar | train, 2 laps | mujoco | yes | DAgger |" in table and "distance (m)" in table


def test_bad_racing_inputs_are_one_line_errors(tmp_path):
    bad = tmp_path / "bad_centerline.csv"
    bad.write_text("x_m, y_m\n1, 2\n")
    result = invoke("eval", "--policy", "expert", "--system", "racecar", "--track", bad, "--out", tmp_path / "o")
    assert result.exit_code == 2 and "line 1: 'x_m, y_m' is not 4 numbers" in result.output
    assert len(result.output.strip().splitlines()) == 1 and not (tmp_path / "o").exists()
    result = invoke("collect", "--system", "quadrotor", "--method", "none", "--episodes", "1", "--track", bad,
                    "--out", tmp_path / "q")
    assert result.exit_code == 2 and "--track is for track-bound systems (racecar)" in result.output
    result = invoke("eval", "--policy", "expert", "--system", "racecar", "--scene", bad, "--out", tmp_path / "s")
    assert result.exit_code == 2 and "pass --track FILE" in result.output
    result = invoke("collect", "--system", "racecar", "--method", "dagger", "--episodes", "1", "--beta", "2",
                    "--out", tmp_path / "d")
    assert result.exit_code == 2 and "beta=2.0 must be in [0, 1]" in result.output
