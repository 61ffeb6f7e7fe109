"""train -> eval -> report end to end at tiny sizes, through the CLI."""

import json
import os
import subprocess
import sys

import pytest
import torch
from typer.testing import CliRunner

from pipelines.cli import app

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    base = tmp_path_factory.mktemp("learn")
    result = invoke("collect", "--system", "quadrotor", "--method", "none", "--episodes", "4", "--out",
                    base / "data", "--no-record")
    assert result.exit_code == 0, result.output
    result = invoke("train", "--dataset", base / "data", "--out", base / "train", "--seeds", "0,1", "--steps", "60",
                    "--batch-size", "32")
    assert result.exit_code == 0, result.output
    return base


def test_train_leaves_lerobot_checkpoints_that_load(trained):
    from lerobot.policies.factory import make_pre_post_processors

    from policies.modeling_safegil_mlp import SafegilMLPPolicy

    for seed in (0, 1):
        ckpt = trained / "train" / f"seed_{seed}" / "checkpoints" / "last" / "pretrained_model"
        policy = SafegilMLPPolicy.from_pretrained(ckpt)
        pre, post = make_pre_post_processors(policy.config, pretrained_path=str(ckpt))
        action = post(policy.select_action(pre({"observation.state": torch.zeros(3, 10)})))
        assert action.shape == (3, 2) and policy.config.system == "quadrotor"
    assert json.loads((trained / "train" / "train.json").read_text())["system"] == "quadrotor"


def test_a_few_lerobot_steps_lower_the_loss(trained):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.factory import make_pre_post_processors

    from policies.modeling_safegil_mlp import SafegilMLPPolicy

    ckpt = trained / "train" / "seed_0" / "checkpoints" / "last" / "pretrained_model"
    policy = SafegilMLPPolicy.from_pretrained(ckpt)
    pre, _ = make_pre_post_processors(policy.config, pretrained_path=str(ckpt))
    ds = LeRobotDataset("local/quadrotor_none", root=trained / "data")
    frames = [ds[i] for i in range(0, len(ds), 3)]
    batch = pre({"observation.state": torch.stack([f["observation.state"] for f in frames]),
                 "action": torch.stack([f["action"] for f in frames])})
    torch.manual_seed(0)
    untrained = SafegilMLPPolicy(policy.config)
    with torch.no_grad():
        before, _ = untrained.forward(batch)
        after, _ = policy.forward(batch)
    assert after < 0.7 * before, (before, after)


def test_eval_and_report(trained):
    for name, policy in (("bc", trained / "train"), ("expert", "expert")):
        result = invoke("eval", "--policy", policy, "--system", "quadrotor", "--starts", "4", "--max-steps", "60",
                        "--out", trained / "runs" / name)
        assert result.exit_code == 0, result.output
    metrics = json.loads((trained / "runs" / "bc" / "metrics.json").read_text())
    assert metrics["n_episodes"] == 4 and metrics["n_checkpoints"] == 2
    assert json.loads((trained / "runs" / "expert" / "metrics.json").read_text())["collision_rate"] == 0.0
    assert {c["method"] for c in metrics["checkpoints"]} == {"none"} and len(metrics["per_start"]) == 4
    assert (trained / "runs" / "bc" / "eval.rrd").stat().st_size > 10_000
    result = invoke("report", "--runs", trained / "runs", "--out", trained / "report")
    assert result.exit_code == 0, result.output
    table = (trained / "report" / "report.md").read_text()
    assert "| quadrotor | quadrotor_test | model | no | BC | 4 | 2 |" in table and "expert" in table
    assert (trained / "report" / "report.png").stat().st_size > 20_000
    # the same scene under another protocol (fewer starts) is a row of its own, labelled with its settings
    result = invoke("eval", "--policy", "expert", "--system", "quadrotor", "--starts", "2", "--max-steps", "60",
                    "--no-record", "--out", trained / "runs" / "expert_2")
    assert result.exit_code == 0, result.output
    result = invoke("report", "--runs", trained / "runs", "--out", trained / "report2")
    assert result.exit_code == 0, result.output
    table = (trained / "report2" / "report.md").read_text()
    assert "| quadrotor_test (2 starts, <= 60 steps) | model | no | expert | - | 1 |" in table
    assert "| quadrotor_test (4 starts, <= 60 steps) | model | no | expert | - | 1 |" in table
    # the report reads each method's name from the metrics: it needs no method's code, and no torch
    script = ("import sys; from pathlib import Path; from pipelines.report import ReportConfig, run; "
              f"run(ReportConfig(runs=Path({str(trained / 'runs')!r}), out_dir=Path({str(trained / 'report3')!r}))); "
              "assert 'torch' not in sys.modules, 'torch was imported'")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env={**os.environ, "SAFEGIL_QUIET": "1"})
    assert done.returncode == 0, done.stderr
    assert (trained / "report3" / "report.md").read_text() == table


def test_eval_with_mujoco_scene_and_safety_filter(trained):
    result = invoke("eval", "--policy", trained / "train" / "seed_0", "--system", "quadrotor", "--starts", "3",
                    "--max-steps", "40", "--dynamics", "mujoco", "--safety-filter", "--no-record",
                    "--out", trained / "filtered")
    assert result.exit_code == 0, result.output
    metrics = json.loads((trained / "filtered" / "metrics.json").read_text())
    assert metrics["config"]["dynamics"] == "mujoco"
    result = invoke("eval", "--policy", trained / "train" / "seed_0", "--system", "quadrotor", "--starts", "3",
                    "--max-steps", "40", "--dynamics", "mujoco", "--no-record", "--out", trained / "plain")
    assert result.exit_code == 0, result.output
    plain = json.loads((trained / "plain" / "metrics.json").read_text())
    # a 60-step policy collides in the plain runs; the filter steps in and prevents some of it
    assert plain["collision_rate"] > 0 and metrics["safety_filter_override_rate"] > 0.05
    assert metrics["collision_rate"] < plain["collision_rate"]


def test_bad_eval_inputs(trained, tmp_path):
    bad_scene = tmp_path / "bad.json"
    bad_scene.write_text("not json")
    (tmp_path / "plain").mkdir()
    cases = [
        (["--policy", tmp_path / "missing", "--system", "quadrotor"], "does not exist"),
        (["--policy", trained / "train", "--system", "unicycle"], "trained on system 'quadrotor', not 'unicycle'"),
        (["--policy", "expert", "--system", "quadrotor", "--scene", bad_scene], "is not valid JSON"),
        (["--policy", "expert", "--system", "quadrotor", "--dynamics", "isaac"],
         "dynamics 'isaac' is not offered by system 'quadrotor'; choose one of: model, mujoco"),
        (["--policy", tmp_path / "plain", "--system", "quadrotor"], "no checkpoint in"),
    ]
    for extra, fragment in cases:
        result = invoke("eval", *extra, "--starts", "2", "--out", tmp_path / "o")
        assert result.exit_code == 2, (extra, result.output)
        errors = [line for line in result.output.splitlines() if line.startswith("error: ")]
        assert len(errors) == 1 and fragment in errors[0], result.output
        assert not (tmp_path / "o").exists()


def test_train_rejects_a_directory_that_is_no_dataset(tmp_path):
    (tmp_path / "plain").mkdir()
    result = invoke("train", "--dataset", tmp_path / "plain", "--out", tmp_path / "t")
    assert result.exit_code == 2 and "is not a LeRobot dataset" in result.output


def _without_timing(value):
    if isinstance(value, dict):
        return {k: _without_timing(v) for k, v in value.items() if k not in ("seconds", "config")}
    if isinstance(value, list):
        return [_without_timing(v) for v in value]
    return value


def test_train_and_eval_run_again_from_their_recorded_configs(trained, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # another directory than the one they ran in
    result = invoke("train", "--config", trained / "train" / "train.json", "--out", "again")
    assert result.exit_code == 0, result.output
    for seed in (0, 1):
        weights = [(root / f"seed_{seed}" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors")
                   .read_bytes() for root in (trained / "train", tmp_path / "again")]
        assert weights[0] == weights[1]
    monkeypatch.chdir(trained)  # the first evaluation names its checkpoint relative to where it runs
    result = invoke("eval", "--policy", "train", "--system", "quadrotor", "--starts", "3", "--max-steps", "40",
                    "--no-record", "--out", tmp_path / "eval")
    assert result.exit_code == 0, result.output
    monkeypatch.chdir(tmp_path)  # and is run again from elsewhere
    result = invoke("eval", "--config", "eval", "--out", "eval_again", "--no-record")
    assert result.exit_code == 0, result.output
    first, again = (json.loads((tmp_path / run / "metrics.json").read_text()) for run in ("eval", "eval_again"))
    assert _without_timing(first) == _without_timing(again) and again["n_episodes"] == 3
    for stage, source in (("train", trained / "train"), ("eval", tmp_path / "eval")):
        refused = invoke(stage, "--config", source, "--seed", "3", "--out", "x")
        assert refused.exit_code == 2 and "--config replays every setting; drop --seed" in refused.output
