"""collect, inspect and view end to end at tiny sizes."""

import json

import pandas as pd
import pytest
from typer.testing import CliRunner

from pipelines.cli import app

runner = CliRunner()
TINY = ["collect", "--system", "unicycle", "--episodes", "2", "--samples", "32", "--horizon", "8", "--top-k", "4"]


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    base = tmp_path_factory.mktemp("c")
    for method in ("mpc-safegil", "none"):
        result = invoke(*TINY, "--method", method, "--out", base / method)
        assert result.exit_code == 0, result.output
    return base


def test_collect_writes_a_complete_dataset(pair):
    root = pair / "mpc-safegil"
    card = (root / "README.md").read_text()
    assert card.startswith("---\n") and "LeRobot" in card and '"num_samples": 32' in card
    config = json.loads((root / "safegil" / "config.json").read_text())
    assert config["config"]["method"] == "mpc-safegil" and config["adversary"]["horizon"] == 8
    assert (root / "safegil" / "recording.rrd").stat().st_size > 10_000
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 2 and info["codebase_version"] == "v3.0"
    assert not list(pair.glob(".*partial*"))


def test_same_command_twice_gives_identical_frames(pair, tmp_path):
    again = tmp_path / "again"
    assert invoke(*TINY, "--method", "mpc-safegil", "--out", again).exit_code == 0
    a = pd.read_parquet(pair / "mpc-safegil" / "data" / "chunk-000" / "file-000.parquet")
    b = pd.read_parquet(again / "data" / "chunk-000" / "file-000.parquet")
    assert a.equals(b)


def test_bad_inputs_are_one_line_errors_and_write_nothing(pair, tmp_path):
    bad_scene = tmp_path / "bad.json"
    bad_scene.write_text('{"obstacles": [{"x": 1, "y": 2, "radius": "big"}]}')
    cases = [
        (["--method", "none", "--system", "boat"], "unknown system 'boat'"),
        (["--method", "chaos"], "unknown method 'chaos'"),
        (["--method", "mpc-safegil", "--d-bar-max", "1.2"], "d_bar_max=1.2 x u_bar must be in [0, 1)"),
        (["--method", "none", "--scene", bad_scene], "radius='big'"),
    ]
    for extra, fragment in cases:
        result = invoke(*TINY, *extra, "--out", tmp_path / "o")
        assert result.exit_code == 2, result.output
        assert result.output.strip().splitlines()[-1].startswith("error: ") and fragment in result.output
        assert not (tmp_path / "o").exists()
    existing = invoke(*TINY, "--method", "none", "--out", pair / "none")
    assert existing.exit_code == 2 and "already exists; pass --overwrite" in existing.output


def test_an_interrupted_collection_leaves_nothing_that_looks_complete(tmp_path, monkeypatch):
    import pipelines.collect as stage

    def interrupted(config, on_episode=None, on_step=None, on_finish=None, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(stage, "collect", interrupted)
    result = invoke(*TINY, "--method", "none", "--out", tmp_path / "ds")
    assert result.exit_code == 130
    assert not (tmp_path / "ds").exists() and list(tmp_path.iterdir()) == []


def test_inspect_compares_guided_and_vanilla(pair, tmp_path):
    out = tmp_path / "inspect"
    result = invoke("inspect", pair / "mpc-safegil", "--against", pair / "none", "--out", out)
    assert result.exit_code == 0, result.output
    stats = json.loads((out / "inspect.json").read_text())["datasets"]
    assert [s["method"] for s in stats] == ["mpc-safegil", "none"]
    for s in stats:
        assert s["episodes"] == 2 and 0 <= s["fraction_frames_near_obstacle"] <= 1
        assert "negative_forward_velocity" in s and sum(s["terminations"].values()) == 2
    assert (out / "inspect.png").stat().st_size > 20_000


def test_inspect_rejects_a_directory_that_is_no_dataset(tmp_path):
    (tmp_path / "plain").mkdir()
    result = invoke("inspect", tmp_path / "plain", "--out", tmp_path / "o")
    assert result.exit_code == 2 and "is not a LeRobot dataset" in result.output


def test_view_finds_the_collection_recording(pair):
    result = invoke("view", pair / "none", "--no-spawn")
    assert result.exit_code == 0 and "recording.rrd" in result.output


def test_full_order_adversary_collection_is_recorded_reproducible_and_in_the_loop(tmp_path):
    """--adversary-dynamics mujoco: the N samples go through the 6-DoF quadrotor; same seed, same frames."""
    pytest.importorskip("mujoco")
    base = ["collect", "--system", "quadrotor", "--method", "mpc-safegil", "--episodes", "2", "--max-steps", "25",
            "--samples", "16", "--horizon", "5", "--top-k", "4", "--no-record"]
    for name, dynamics in (("full", "mujoco"), ("again", "mujoco"), ("model", "model")):
        result = invoke(*base, "--adversary-dynamics", dynamics, "--out", tmp_path / name)
        assert result.exit_code == 0, result.output
    config = json.loads((tmp_path / "full" / "safegil" / "config.json").read_text())
    assert config["config"]["adversary_dynamics"] == "mujoco"
    assert '"adversary_dynamics": "mujoco"' in (tmp_path / "full" / "README.md").read_text()

    def frames(name):
        return pd.concat(pd.read_parquet(p) for p in sorted((tmp_path / name / "data").rglob("*.parquet")))

    full, again, model = frames("full"), frames("again"), frames("model")
    assert full.equals(again)
    # Same seeds, same expert: the rollouts start alike, and the simulator's d* differs from the model's somewhere.
    assert full["observation.state"].iloc[0].tolist() == model["observation.state"].iloc[0].tolist()
    assert not all((a == b).all() for a, b in zip(full["disturbance"], model["disturbance"], strict=False))


def test_episodes_can_run_in_the_mujoco_world_with_the_adversary_on_its_own_state(tmp_path):
    """--dynamics mujoco: the episodes step through the 6-DoF quadrotor (the expert still plans on the 4D model);
    with --adversary-dynamics mujoco the adversary starts its samples from the world's full state."""
    pytest.importorskip("mujoco")
    base = ["collect", "--system", "quadrotor", "--method", "mpc-safegil", "--episodes", "2", "--max-steps", "20",
            "--samples", "16", "--horizon", "5", "--top-k", "4", "--no-record"]
    runs = {"world": ["--dynamics", "mujoco", "--adversary-dynamics", "mujoco"],
            "again": ["--dynamics", "mujoco", "--adversary-dynamics", "mujoco"], "model": []}
    for name, extra in runs.items():
        result = invoke(*base, *extra, "--out", tmp_path / name)
        assert result.exit_code == 0, result.output
    config = json.loads((tmp_path / "world" / "safegil" / "config.json").read_text())["config"]
    assert config["dynamics"] == "mujoco" and config["adversary_dynamics"] == "mujoco"
    assert '"dynamics": "mujoco"' in (tmp_path / "world" / "README.md").read_text()

    def states(name):
        frames = pd.concat(pd.read_parquet(p) for p in sorted((tmp_path / name / "data").rglob("*.parquet")))
        return frames["observation.environment_state"].tolist()

    world, again, model = states("world"), states("again"), states("model")
    assert [list(s) for s in world] == [list(s) for s in again]
    assert list(world[0]) == list(model[0])  # the same start
    steps = zip(world[1:5], model[1:5], strict=True)
    assert any(abs(a - b) > 1e-3 for s, m in steps for a, b in zip(s, m, strict=True))  # the attitude loop's lag


def test_quadruped_collection_runs_the_robot_and_its_adversary_through_mujoco(tmp_path):
    """The quadruped's episodes and the adversary's samples are the MuJoCo robot; same seed, same frames; the
    dataset holds the 92-D observation and the recording the robot's 3D view."""
    pytest.importorskip("mujoco")
    base = ["collect", "--system", "quadruped", "--method", "mpc-safegil", "--episodes", "1", "--max-steps", "12",
            "--samples", "4", "--horizon", "3", "--top-k", "2"]
    for name in ("a", "b"):
        result = invoke(*base, "--out", tmp_path / name, *(["--no-record"] if name == "b" else []))
        assert result.exit_code == 0, result.output
    config = json.loads((tmp_path / "a" / "safegil" / "config.json").read_text())
    assert config["config"]["adversary_dynamics"] == config["config"]["dynamics"] == "mujoco"  # the system's default
    info = json.loads((tmp_path / "a" / "meta" / "info.json").read_text())
    assert info["features"]["observation.state"]["shape"] == [92]
    assert info["features"]["observation.environment_state"]["shape"] == [44]

    def frames(name):
        return pd.concat(pd.read_parquet(p) for p in sorted((tmp_path / name / "data").rglob("*.parquet")))

    a, b = frames("a"), frames("b")
    assert a.equals(b) and len(a) == 12
    assert any(abs(d).max() > 0 for d in a["disturbance"])  # the adversary pushed
    recording = (tmp_path / "a" / "safegil" / "recording.rrd").read_bytes()
    assert b"robot3d/trunk" in recording and b"feet/FR_contact" in recording


def test_config_replays_a_recorded_collection_file_for_file(tmp_path):
    """`collect --config DIR/safegil/config.json` runs the recorded collection again: every file identical but the
    wall time in summary.json, whichever settings were explicit (the adversary's) or left to the preset."""
    result = invoke("collect", "--system", "unicycle", "--method", "mpc-safegil", "--episodes", "2", "--seed", "3",
                    "--samples", "16", "--horizon", "5", "--d-bar-max", "0.5", "--max-steps", "30", "--no-record",
                    "--out", tmp_path / "first")
    assert result.exit_code == 0, result.output
    result = invoke("collect", "--config", tmp_path / "first" / "safegil" / "config.json", "--no-record",
                    "--out", tmp_path / "again")
    assert result.exit_code == 0, result.output
    files = sorted(str(p.relative_to(tmp_path / "first")) for p in (tmp_path / "first").rglob("*") if p.is_file())
    differ = [f for f in files if (tmp_path / "first" / f).read_bytes() != (tmp_path / "again" / f).read_bytes()]
    assert "safegil/config.json" in files and differ == ["safegil/summary.json"]
    result = invoke("collect", "--config", tmp_path / "first", "--seed", "4", "--out", tmp_path / "other")
    assert result.exit_code == 2 and "--config replays every setting; drop --seed" in result.output
    assert not (tmp_path / "other").exists()
