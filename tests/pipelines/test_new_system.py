"""Adding a system is one registration: a system defined here goes through collect, train, eval and report."""

import json

import torch
from typer.testing import CliRunner

from pipelines.cli import app
from safegil_data.mppi import MPPIConfig
from safegil_data.registry import register_system, system_names
from safegil_data.scenes import default_test_scene
from safegil_data.systems.task import ExpertConfig, Preset, TaskSystem
from safegil_data.systems.unicycle import Unicycle

runner = CliRunner()


@register_system("cautious_rover")
class CautiousRover(Unicycle):
    """A slower ground robot: forward speed at most 0.8 m/s, no reversing, its own preset."""

    name = "cautious_rover"
    preset = Preset(d_bar_max_fraction=0.5, adversary=MPPIConfig(num_samples=32, horizon=8, top_k=4),
                    expert=ExpertConfig(num_samples=64, horizon=20), max_steps=30,
                    task="creep toward the goal without touching the cylinders")

    def __init__(self, dt: float = 0.1) -> None:
        self.dt = float(dt)
        TaskSystem.__init__(self, torch.tensor([0.0, -1.0]), torch.tensor([0.8, 1.0]))


def invoke(*args):
    result = runner.invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    return result


def test_a_system_registered_in_a_test_runs_every_stage(tmp_path):
    assert "cautious_rover" in system_names(tasks_only=True)
    invoke("collect", "--system", "cautious_rover", "--method", "mpc-safegil", "--episodes", "2", "--out",
           tmp_path / "data", "--no-record")
    config = json.loads((tmp_path / "data" / "safegil" / "config.json").read_text())
    assert config["config"]["system"] == "cautious_rover" and config["adversary"]["num_samples"] == 32
    invoke("train", "--dataset", tmp_path / "data", "--out", tmp_path / "train", "--steps", "5", "--batch-size", "8")
    invoke("eval", "--policy", tmp_path / "train", "--system", "cautious_rover", "--scene",
           default_test_scene("unicycle"), "--starts", "2", "--max-steps", "5", "--no-record", "--out",
           tmp_path / "runs" / "guided")
    metrics = json.loads((tmp_path / "runs" / "guided" / "metrics.json").read_text())
    assert metrics["system"] == "cautious_rover" and metrics["checkpoints"][0]["method"] == "mpc-safegil"
    invoke("report", "--runs", tmp_path / "runs", "--out", tmp_path / "report")
    assert "| cautious_rover | unicycle_test | model | no | MPC-SafeGIL | 2 | 1 |" in \
        (tmp_path / "report" / "report.md").read_text()
