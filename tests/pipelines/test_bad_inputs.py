"""The bad-input matrix: every case is exit status 2, one line naming the value, no traceback, nothing written.

Inputs live in a module fixture; each case runs in its own empty directory and must leave it as it was.
"""

import json
import shutil

import pytest
import torch
from typer.testing import CliRunner

from pipelines.cli import app

runner = CliRunner()
TINY = ["--samples", "16", "--horizon", "4", "--top-k", "2"]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    base = tmp_path_factory.mktemp("inputs")
    for system in ("unicycle", "quadrotor"):
        result = runner.invoke(app, ["collect", "--system", system, "--method", "none", "--episodes", "1",
                                     "--max-steps", "5", "--out", str(base / system), "--no-record"])
        assert result.exit_code == 0, result.output
    scenes = {
        "bad_json": "not json",
        "not_list": '{"obstacles": 3}',
        "radius_str": '{"obstacles": [{"x": 1, "y": 2, "radius": "big"}]}',
        "radius_neg": '{"obstacles": [{"x": 1, "y": 2, "radius": -1}]}',
        "empty": '{"obstacles": []}',
        "on_goal": '{"obstacles": [{"x": 10, "y": 0, "radius": 0.5}]}',
        "on_start": '{"obstacles": [{"x": 0, "y": 0, "radius": 0.5}], "start": [0, 0, 0]}',
        "bounds": '{"obstacles": [{"x": 5, "y": 0, "radius": 0.5}], "bounds": [[1, 0], [0, 1]]}',
        "good": '{"obstacles": [{"x": 5, "y": 0, "radius": 0.5}]}',
    }
    for name, text in scenes.items():
        (base / f"{name}.json").write_text(text)
    (base / "short_centerline.csv").write_text("x_m, y_m\n1, 2\n")
    ring = [(10 * torch.cos(t).item(), 10 * torch.sin(t).item()) for t in torch.linspace(0, 6.28, 40)[:-1]]
    crossing = ring[:20] + [(x, -y) for x, y in ring[20:]][::-1]
    (base / "crossing_centerline.csv").write_text("".join(f"{x}, {y}, 1, 1\n" for x, y in crossing))
    (base / "folded_centerline.csv").write_text("".join(f"{x / 4}, {y / 4}, 3, 3\n" for x, y in ring))
    edited = base / "edited"
    shutil.copytree(base / "unicycle", edited)
    shutil.rmtree(edited / "safegil")
    corrupt = base / "corrupt_info"
    shutil.copytree(base / "unicycle", corrupt)
    (corrupt / "meta" / "info.json").write_text("{oops")
    bad_parquet = base / "bad_parquet"
    shutil.copytree(base / "unicycle", bad_parquet)
    (bad_parquet / "data" / "chunk-000" / "file-000.parquet").write_bytes(b"not parquet")
    no_data = base / "no_data"
    shutil.copytree(base / "unicycle", no_data)
    shutil.rmtree(no_data / "data")
    merged = base / "merged"  # what `safegil edit merge` records beside its data
    shutil.copytree(base / "unicycle", merged)
    recorded = json.loads((merged / "safegil" / "config.json").read_text())
    (merged / "safegil" / "config.json").write_text(json.dumps({**recorded, "edit": {"operation": "merge"}}))
    (base / "plain").mkdir()
    (base / "a_file").write_text("x")
    (base / "runs_bad" / "r").mkdir(parents=True)
    (base / "runs_bad" / "r" / "metrics.json").write_text("{}")
    (base / "empty_runs").mkdir()
    return base


# (command, fragment of the one-line error); {X} is replaced by the inputs directory, OUT by a fresh output path
COLLECT = ["collect", "--system", "unicycle", "--method", "none", "--episodes", "1", "--out", "OUT"]
EVAL = ["eval", "--policy", "expert", "--system", "unicycle", "--out", "OUT"]
TRAIN = ["train", "--dataset", "{X}/unicycle", "--out", "OUT"]
CASES = [
    # collect
    (["collect", "--system", "nope", "--method", "none", "--episodes", "1", "--out", "OUT"], "unknown system 'nope'"),
    (["collect", "--system", "dubins", "--method", "none", "--episodes", "1", "--out", "OUT"], "'dubins' has no task"),
    (["collect", "--system", "unicycle", "--method", "nope", "--episodes", "1", "--out", "OUT"], "method 'nope'"),
    ([*COLLECT[:6], "0", *COLLECT[7:]], "episodes=0"),
    ([*COLLECT[:6], "-3", *COLLECT[7:]], "episodes=-3"),
    ([*COLLECT[:6], "1000000000", *COLLECT[7:]], "episodes=1000000000"),
    ([*COLLECT[:6], "100000000000000000000", *COLLECT[7:]], "episodes=100000000000000000000"),
    ([*COLLECT, "--seed", "-1"], "seed=-1"),
    ([*COLLECT, "-N", "0"], "N=0"),
    ([*COLLECT, "-N", "-5"], "N=-5"),
    ([*COLLECT, "-H", "0"], "H=0"),
    ([*COLLECT, "-K", "0"], "K=0"),
    ([*COLLECT, "-K", "5000"], "K=5000"),
    ([*COLLECT, "--temperature", "0"], "lambda=0"),
    ([*COLLECT, "--temperature", "-1"], "lambda=-1"),
    ([*COLLECT, "--d-bar-max", "1.0"], "d_bar_max=1.0"),
    ([*COLLECT, "--d-bar-max", "-0.1"], "d_bar_max=-0.1"),
    ([*COLLECT, "--max-steps", "0"], "max_steps=0"),
    ([*COLLECT, "--batch-size", "0"], "batch_size=0"),
    ([*COLLECT, "--device", "tpu"], "device='tpu'"),
    ([*COLLECT, "--scene", "{X}/missing.json"], "missing.json' does not exist"),
    ([*COLLECT, "--scene", "{X}/bad_json.json"], "is not valid JSON"),
    ([*COLLECT, "--scene", "{X}/not_list.json"], "'obstacles' must be a list"),
    ([*COLLECT, "--scene", "{X}/radius_str.json"], "radius='big'"),
    ([*COLLECT, "--scene", "{X}/radius_neg.json"], "radius=-1"),
    ([*COLLECT, "--scene", "{X}/empty.json"], "has no obstacles"),
    ([*COLLECT, "--scene", "{X}/on_goal.json"], "the goal (10, 0) lies inside obstacles[0]"),
    ([*COLLECT, "--scene", "{X}/on_start.json"], "the start (0, 0) lies inside obstacles[0]"),
    ([*COLLECT, "--scene", "{X}/bounds.json"], "bounds for x = [1.0, 0.0]"),
    (["collect", "--system", "racecar", "--method", "none", "--episodes", "1", "--scene", "{X}/good.json", "--out",
      "OUT"], "drives on a track"),
    ([*COLLECT, "--track", "{X}/short_centerline.csv"], "--track is for track-bound systems (racecar)"),
    (["collect", "--system", "racecar", "--method", "none", "--episodes", "1", "--track", "{X}/nope.csv", "--out",
      "OUT"], "nope.csv"),
    (["collect", "--system", "racecar", "--method", "none", "--episodes", "1", "--track", "{X}/short_centerline.csv",
      "--out", "OUT"], "'x_m, y_m' is not 4 numbers"),
    (["collect", "--system", "racecar", "--method", "none", "--episodes", "1", "--track",
      "{X}/crossing_centerline.csv", "--out", "OUT"], "crosses itself"),
    (["collect", "--system", "racecar", "--method", "none", "--episodes", "1", "--track",
      "{X}/folded_centerline.csv", "--out", "OUT"], "folds over itself"),
    ([*COLLECT, "--repo-id", "../../etc x"], "repo id '../../etc x'"),
    ([*COLLECT, "--repo-id", "a--b"], "repo id 'a--b'"),
    ([*COLLECT[:-1], "{X}/unicycle"], "already exists; pass --overwrite"),
    ([*COLLECT[:-1], "{X}/a_file", "--overwrite"], "is a file, not a directory"),
    ([*COLLECT[:-1], "{X}", "--scene", "{X}/good.json", "--overwrite"], "overlaps the input"),
    ([*COLLECT[:4], "mpc-safegil", *COLLECT[5:], "--adversary-dynamics", "mujoco"],
     "adversary dynamics 'mujoco' is not offered by system 'unicycle'; choose one of: model"),
    (["collect", "--system", "quadrotor", "--method", "mpc-safegil", "--episodes", "1", "--out", "OUT",
      "--adversary-dynamics", "mujoco", "--compile"], "is a simulator: drop --compile"),
    (["collect", "--method", "none", "--out", "OUT"], "give --system, --episodes (or --config FILE"),
    (["collect", "--config", "{X}/missing.json", "--out", "OUT"], "missing.json' does not exist"),
    (["collect", "--config", "{X}/bad_json.json", "--out", "OUT"], "is not a config.json written by `safegil collect`"),
    ([*COLLECT, "--dynamics", "nope"], "dynamics 'nope' is not offered by system 'unicycle'; choose one of: model"),
    (["collect", "--system", "quadruped", "--method", "none", "--episodes", "1", "--dynamics", "model", "--out",
      "OUT"], "dynamics 'model' is not offered by system 'quadruped'; choose one of: mujoco"),
    (["collect", "--system", "quadruped", "--method", "none", "--episodes", "1", "--dynamics", "unicycle", "--out",
      "OUT"], "dynamics 'unicycle' is not offered by system 'quadruped'; choose one of: mujoco"),
    (["collect", "--system", "racecar", "--method", "dagger", "--episodes", "1", "--beta", "2", "--out", "OUT"],
     "beta=2.0"),
    (["collect", "--system", "racecar", "--method", "dagger", "--episodes", "1", "--rounds", "0", "--out", "OUT"],
     "rounds=0"),
    (["collect", "--system", "racecar", "--method", "dagger", "--episodes", "1", "--dagger-hidden", "a,b", "--out",
      "OUT"], "--dagger-hidden='a,b'"),
    # train
    (["train", "--dataset", "{X}/missing", "--out", "OUT"], "missing' is not a LeRobot dataset"),
    (["train", "--dataset", "{X}/plain", "--out", "OUT"], "plain' is not a LeRobot dataset"),
    (["train", "--dataset", "{X}/corrupt_info", "--out", "OUT"], "info.json' is not valid JSON"),
    (["train", "--dataset", "{X}/bad_parquet", "--out", "OUT"], "file-000.parquet' is not a readable parquet"),
    (["train", "--dataset", "{X}/no_data", "--out", "OUT"], "has no parquet files under data/"),
    ([*TRAIN, "--steps", "0"], "steps=0"),
    ([*TRAIN, "--batch-size", "0"], "batch_size=0"),
    ([*TRAIN, "--lr", "0"], "lr=0.0"),
    ([*TRAIN, "--lr", "-1"], "lr=-1.0"),
    ([*TRAIN, "--hidden", "64,-3"], "hidden=64,-3"),
    ([*TRAIN, "--hidden", "a,b"], "--hidden='a,b'"),
    ([*TRAIN, "--activation", "swish"], "activation='swish'"),
    ([*TRAIN, "--seeds", "1,1"], "seeds=1,1"),
    ([*TRAIN, "--seeds", "-1"], "seeds=-1"),
    ([*TRAIN, "--device", "tpu"], "device='tpu'"),
    ([*TRAIN, "--num-workers", "-1"], "num_workers=-1"),
    ([*TRAIN, "--threads", "0"], "threads=0"),
    ([*TRAIN, "--episodes", "0"], "episodes=0 must be in [1, 1]"),
    ([*TRAIN, "--episodes", "2"], "episodes=2 must be in [1, 1]"),
    ([*TRAIN, "--method", "ppo"], "method='ppo' must be one of bc, gail"),
    ([*TRAIN, "--method", "gail", "--env-steps", "0"], "gail env_steps=0 must be >= 1"),
    ([*TRAIN, "--method", "gail", "--env-steps", "100"], "gail env_steps=100 must be at least one rollout"),
    ([*TRAIN, "--method", "gail", "--gail-envs", "0"], "gail num_envs=0 must be >= 1"),
    ([*TRAIN, "--method", "gail", "--gail-bc-steps", "-1"], "bc_steps=-1 must be >= 0"),
    ([*TRAIN, "--env-steps", "5000"], "--method bc takes none of them"),
    (["train", "--out", "OUT"], "give --dataset (or --config FILE"),
    (["train", "--config", "{X}/missing", "--out", "OUT"], "missing' does not exist"),
    (["train", "--config", "{X}/unicycle/meta/info.json", "--out", "OUT"], "is not a train.json written by"),
    (["eval", "--system", "unicycle", "--out", "OUT"], "give --policy"),
    (["eval", "--config", "{X}/plain", "--out", "OUT"], "plain/metrics.json' does not exist"),
    (["eval", "--config", "{X}/a_file", "--out", "OUT"], "is not a metrics.json written by `safegil eval`"),
    (["train", "--dataset", "{X}/unicycle", "--out", "{X}/unicycle", "--overwrite"], "overlaps the input"),
    (["train", "--dataset", "{X}/unicycle/data", "--out", "{X}/unicycle", "--overwrite"], "overlaps the input"),
    (["train", "--dataset", "{X}/unicycle", "--out", "{X}/unicycle/sub", "--overwrite"], "overlaps the input"),
    (["train", "--dataset", "{X}/unicycle", "--out", "{X}/quadrotor"], "already exists"),
    # eval
    (["eval", "--policy", "{X}/missing", "--system", "unicycle", "--out", "OUT"], "missing' does not exist"),
    (["eval", "--policy", "expert", "--system", "nope", "--out", "OUT"], "unknown system 'nope'"),
    ([*EVAL, "--dynamics", "isaac"], "dynamics 'isaac' is not offered by system"),
    ([*EVAL, "--starts", "0"], "starts=0"),
    ([*EVAL, "--scenes", "-1"], "--scenes=-1"),
    ([*EVAL, "--scene-seed", "-1"], "--scene-seed=-1"),
    ([*EVAL, "--safety-filter", "--filter-every", "0"], "--filter-every=0"),
    ([*EVAL, "--scene", "{X}/bad_json.json"], "is not valid JSON"),
    ([*EVAL, "--scene", "{X}/empty.json"], "has no obstacles"),
    ([*EVAL, "--scene", "{X}/on_goal.json"], "the goal (10, 0)"),
    ([*EVAL, "--device", "tpu"], "device='tpu'"),
    ([*EVAL, "--laps", "2"], "--laps is for track-bound systems (racecar)"),
    ([*EVAL, "--track", "{X}/short_centerline.csv"], "--track is for track-bound systems (racecar)"),
    (["eval", "--policy", "expert", "--system", "racecar", "--scene", "{X}/good.json", "--out", "OUT"],
     "drives on a track"),
    (["eval", "--policy", "expert", "--system", "racecar", "--scenes", "3", "--out", "OUT"], "drives on a track"),
    (["eval", "--policy", "expert", "--system", "racecar", "--track", "{X}/nope.csv", "--out", "OUT"],
     "nope.csv' does not exist"),
    (["eval", "--policy", "expert", "--system", "racecar", "--track", "{X}/crossing_centerline.csv", "--out", "OUT"],
     "crosses itself"),
    (["eval", "--policy", "{X}/plain", "--system", "unicycle", "--out", "OUT"], "no checkpoint in"),
    (["eval", "--policy", "{X}/plain", "--system", "unicycle", "--out", "{X}/plain/o"], "overlaps the input"),
    (["eval", "--policy", "expert", "--system", "unicycle", "--scene", "{X}/good.json", "--out", "{X}/good.json",
      "--overwrite"], "overlaps the input"),
    # inspect
    (["inspect", "{X}/plain", "--out", "OUT"], "plain' is not a LeRobot dataset"),
    (["inspect", "{X}/corrupt_info", "--out", "OUT"], "info.json' is not valid JSON"),
    (["inspect", "{X}/bad_parquet", "--out", "OUT"], "is not a readable parquet file"),
    (["inspect", "{X}/edited", "--out", "OUT"], "edited' has no safegil/config.json"),
    (["inspect", "{X}/unicycle", "--against", "{X}/quadrotor", "--out", "OUT"], "different systems"),
    (["inspect", "{X}/unicycle", "--out", "{X}/unicycle", "--overwrite"], "overlaps the input"),
    (["inspect", "{X}/unicycle", "--out", "{X}/unicycle/meta", "--overwrite"], "overlaps the input"),
    (["collect", "--config", "{X}/merged", "--out", "OUT"], "written by `safegil edit merge`"),
    # edit
    (["edit", "subset", "{X}/unicycle", "--episodes", "0:2", "--out", "OUT"], "'0:2' must lie in 0:1"),
    (["edit", "subset", "{X}/unicycle", "--episodes", "1:0", "--out", "OUT"], "'1:0' must lie in 0:1"),
    (["edit", "subset", "{X}/unicycle", "--episodes", "-1", "--out", "OUT"], "'-1' must lie in 0:1"),
    (["edit", "subset", "{X}/unicycle", "--episodes", "first", "--out", "OUT"], "'first' must be an index"),
    (["edit", "subset", "{X}/unicycle", "--episodes", "0,0", "--out", "OUT"], "selects episode 0 more than once"),
    (["edit", "subset", "{X}/plain", "--episodes", "0", "--out", "OUT"], "plain' is not a LeRobot dataset"),
    (["edit", "subset", "{X}/edited", "--episodes", "0", "--out", "OUT"], "edited' has no safegil/config.json"),
    (["edit", "subset", "{X}/unicycle", "--episodes", "0", "--out", "{X}/unicycle", "--overwrite"],
     "overlaps the input"),
    (["edit", "subset", "{X}/unicycle", "--episodes", "0", "--out", "OUT", "--repo-id", "../../etc x"],
     "not a valid hub repo id"),
    (["edit", "merge", "{X}/unicycle", "--out", "OUT"], "merge takes two or more datasets, got 1"),
    (["edit", "merge", "{X}/unicycle", "{X}/unicycle", "--out", "OUT"], "names one dataset twice"),
    (["edit", "merge", "{X}/unicycle", "{X}/quadrotor", "--out", "OUT"], "they differ in system"),
    (["edit", "merge", "{X}/unicycle", "{X}/bad_parquet", "--out", "OUT"], "is not a readable parquet file"),
    (["edit", "merge", "{X}/unicycle", "{X}/merged", "--out", "{X}/merged/x"], "overlaps the input"),
    # report
    (["report", "--runs", "{X}/empty_runs", "--out", "OUT"], "no metrics.json under"),
    (["report", "--runs", "{X}/runs_bad", "--out", "OUT"], "is not a metrics.json written by `safegil eval`"),
    (["report", "--runs", "{X}/runs_bad", "--out", "{X}/runs_bad/report"], "overlaps the input"),
    # bench
    (["bench", "mppi", "--out", "OUT", "--min-time", "-1"], "min_time=-1.0"),
    (["bench", "mppi", "--out", "OUT", "--batches", "0"], "batches=(0,)"),
    (["bench", "mppi", "--out", "OUT", "--batches", "x"], "--batches='x'"),
    (["bench", "collect", "--out", "OUT", "--system", "racecar"], "system='racecar'"),
    (["bench", "collect", "--out", "OUT", "--episodes", "0"], "episodes=0"),
    (["bench", "write", "--out", "OUT", "--episodes", "0"], "episodes=0"),
    (["bench", "write", "--out", "OUT", "--frames", "0"], "frames=0"),
    (["bench", "train", "--out", "OUT", "--batches", "0"], "batches=(0,)"),
    (["bench", "train", "--out", "OUT", "--episodes", "0"], "episodes=0"),
    (["bench", "train", "--out", "OUT", "--repeats", "0"], "repeats=0"),
    (["bench", "train", "--out", "OUT", "--threads", "0"], "threads=0"),
    (["bench", "scale", "--out", "OUT", "--workers", "0"], "workers=(0,)"),
    (["bench", "quadruped", "--out", "OUT", "--robots", "0"], "robots=0 must be >= 1"),
    (["bench", "scale", "--out", "OUT", "--samples", "0"], "num_samples N=0 must be >= 1"),
    (["bench", "scale", "--out", "OUT", "--system", "unicycle"], "'mujoco' is not offered by system 'unicycle'"),
    (["bench", "scale", "--out", "OUT", "--system", "nope"], "unknown system 'nope'"),
    # verify and view
    (["verify", "dubins", "--out", "OUT", "--n-states", "0"], "n_states=0"),
    (["verify", "dubins", "--out", "OUT", "--scene", "{X}/empty.json"], "has no obstacles"),
    (["verify", "dubins", "--out", "OUT", "--device", "tpu"], "device='tpu'"),
    (["verify", "full-order", "--out", "OUT", "--system", "unicycle"], "offers no full-order adversary dynamics"),
    (["verify", "full-order", "--out", "OUT", "--system", "nope"], "unknown system 'nope'"),
    (["verify", "full-order", "--out", "OUT", "--n-states", "0"], "n_states=0"),
    (["verify", "full-order", "--out", "OUT", "--budget-samples", "0"], "num_samples N=0"),
    (["view", "{X}/missing"], "missing' does not exist"),
    (["view", "{X}/plain"], "no .rrd recording in"),
]
if not torch.cuda.is_available():
    CASES += [([*COLLECT, "--device", "cuda"], "torch sees no CUDA device"),
              ([*TRAIN, "--device", "cuda"], "torch sees no CUDA device")]


def _tree(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


@pytest.mark.parametrize("args, fragment", CASES, ids=[f"{a[0]}-{i}" for i, (a, _) in enumerate(CASES)])
def test_bad_input_is_one_line_error_that_writes_nothing(inputs, tmp_path, args, fragment):
    before = _tree(inputs)
    argv = [a.replace("{X}", str(inputs)).replace("OUT", str(tmp_path / "out")) for a in args]
    result = runner.invoke(app, argv)
    lines = result.output.strip().splitlines()
    assert result.exit_code == 2, result.output
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in result.output, result.output
    assert fragment in lines[0], lines[0]
    assert list(tmp_path.iterdir()) == [] and _tree(inputs) == before


def test_the_matrix_covers_every_stage():
    assert len(CASES) >= 80
    assert {a[0] for a, _ in CASES} == {"collect", "train", "eval", "inspect", "edit", "report", "bench", "verify",
                                        "view"}


def test_the_datasets_the_matrix_reads_are_fine(inputs):
    info = json.loads((inputs / "unicycle" / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 1 and info["robot_type"] == "unicycle"
