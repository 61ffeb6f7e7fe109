"""safegil among the ecosystem's tools: the hub, lerobot's loaders, byte-identical files, Rerun ids, the shell."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from pipelines import push
from pipelines.cli import app

runner = CliRunner()
REPO = Path(__file__).resolve().parents[2]
TINY = ["collect", "--system", "unicycle", "--method", "mpc-safegil", "--episodes", "2", "--samples", "16",
        "--horizon", "4", "--top-k", "2", "--max-steps", "8"]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("eco") / "data"
    result = runner.invoke(app, [*TINY, "--out", str(root)])
    assert result.exit_code == 0, result.output
    return root


class FakeHub:
    """Records what an HfApi would have been asked to do, and what the uploaded folder held."""

    def __init__(self):
        self.calls, self.uploaded = [], {}

    def __getattr__(self, name):
        def call(*args, **kwargs):
            self.calls.append(name)
            if name == "upload_folder":
                root = Path(kwargs["folder_path"])
                self.uploaded = {str(p.relative_to(root)): p.read_bytes() for p in root.rglob("*") if p.is_file()}

        return call


def test_push_uploads_the_folder_with_safegils_card_and_tags_the_version(dataset):
    hub = FakeHub()
    url = push.run(push.PushConfig(dataset=dataset, repo_id="someone/unicycle_guided"), api=hub)
    assert url.endswith("datasets/someone/unicycle_guided")
    assert hub.calls == ["create_repo", "upload_folder", "delete_tag", "create_tag"]
    assert hub.uploaded["README.md"] == (dataset / "README.md").read_bytes()  # safegil's card, not lerobot's
    assert b"num_samples" in hub.uploaded["README.md"] and "safegil/config.json" in hub.uploaded


def test_push_refuses_offline_mode_in_one_line(dataset, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    result = runner.invoke(app, ["push", str(dataset), "--repo-id", "someone/x"])
    assert result.exit_code == 2 and "HF_HUB_OFFLINE=1" in result.output


def test_importing_the_library_and_the_plugin_leaves_offline_mode_alone():
    env = {k: v for k, v in os.environ.items() if k != "HF_HUB_OFFLINE"}
    code = "import os, policies, safegil_data.dataset; print(os.environ.get('HF_HUB_OFFLINE'))"
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "None"


def _collect_in_process_with_hash_seed(out: Path, hash_seed: str) -> None:
    env = {**os.environ, "PYTHONHASHSEED": hash_seed, "SAFEGIL_QUIET": "1"}
    code = "import sys; from pipelines.cli import main; sys.argv = ['safegil', *sys.argv[1:]]; main()"
    subprocess.run([sys.executable, "-c", code, *TINY, "--out", str(out)], cwd=REPO, env=env, check=True,
                   capture_output=True)


@pytest.mark.slow
def test_identical_runs_give_identical_bytes_and_an_equal_recording(tmp_path):
    _collect_in_process_with_hash_seed(tmp_path / "a", "1")
    _collect_in_process_with_hash_seed(tmp_path / "b", "2")  # lerobot's stats key order follows the hash seed
    files = sorted(str(p.relative_to(tmp_path / "a")) for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert "meta/stats.json" in files and "safegil/recording.rrd" in files
    different = [f for f in files if (tmp_path / "a" / f).read_bytes() != (tmp_path / "b" / f).read_bytes()]
    assert set(different) <= {"safegil/recording.rrd", "safegil/summary.json"}  # every other file byte-identical

    def untimed(root):  # the summary's wall-time fields are the only thing in it that may differ
        summary = json.loads((root / "safegil" / "summary.json").read_text())
        return {k: v for k, v in summary.items() if k not in ("seconds", "frames_per_s")}

    assert untimed(tmp_path / "a") == untimed(tmp_path / "b")
    rerun = Path(sys.executable).parent / "rerun"
    compared = subprocess.run([str(rerun), "rrd", "compare", "--unordered",
                               str(tmp_path / "a" / "safegil" / "recording.rrd"),
                               str(tmp_path / "b" / "safegil" / "recording.rrd")], capture_output=True, text=True)
    assert compared.returncode == 0, compared.stdout + compared.stderr  # the recording's content is identical


def test_recording_ids_are_unique_per_artifact_and_stable_per_content(dataset):
    from pipelines.collect import CollectConfig, recording_id
    from pipelines.evaluate import EvalConfig
    from pipelines.evaluate import recording_id as eval_id
    from safegil_data.collection import CollectionConfig

    def collect_id(seed):
        config = CollectConfig(out_dir=Path("x"), collection=CollectionConfig("unicycle", "none", 2, seed=seed))
        return recording_id(config, config.collection.resolved())

    assert collect_id(0) == collect_id(0) != collect_id(1)  # the repo id is the same for both seeds
    model = eval_id(EvalConfig(policy="expert", system="unicycle", out_dir=Path("runs/model/guided")))
    mujoco = eval_id(EvalConfig(policy="expert", system="unicycle", out_dir=Path("runs/mujoco/guided"),
                                dynamics="mujoco"))
    assert model != mujoco and model.startswith("eval-guided-")


def test_the_console_script_turns_usage_errors_into_one_line():
    script = Path(sys.executable).parent / "safegil"
    result = subprocess.run([str(script), "collect", "--system", "unicycle", "--method", "none", "--episodes",
                             "many", "--out", "x"], capture_output=True, text=True)
    assert result.returncode == 2 and result.stderr.count("\n") == 1 and result.stderr.startswith("error: ")
    assert "'--episodes'" in result.stderr
    version = subprocess.run([str(script), "--version"], capture_output=True, text=True, check=True)
    assert version.stdout.startswith("safegil ")


def test_a_dataset_edited_by_lerobot_tools_gets_a_clear_message(dataset, tmp_path):
    import pandas as pd

    from safegil_data.dataset import read_episode_metadata
    from safegil_data.errors import SafegilError

    edited = tmp_path / "edited"
    import shutil

    shutil.copytree(dataset, edited)
    for path in (edited / "meta" / "episodes").rglob("*.parquet"):  # what lerobot-edit-dataset writes back
        frame = pd.read_parquet(path)
        frame.drop(columns=[c for c in frame.columns if c.startswith("safegil/")]).to_parquet(path)
    with pytest.raises(SafegilError, match="lacks the per-episode safegil metadata"):
        read_episode_metadata(edited)
    assert json.loads((edited / "meta" / "info.json").read_text())["total_episodes"] == 2
