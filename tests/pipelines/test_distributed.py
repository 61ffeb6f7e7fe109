"""Collection on a local Ray cluster: the same dataset as one process, even when a worker is killed mid-task."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from pipelines.cli import app

pytest.importorskip("ray")
runner = CliRunner()
ARGS = ["collect", "--system", "unicycle", "--method", "mpc-safegil", "--episodes", "4", "--batch-size", "1",
        "--seed", "5", "--samples", "32", "--horizon", "8", "--top-k", "4", "--no-record"]


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
            and p.name != "summary.json"}  # summary.json: wall time and the cluster used


def _wave_workers() -> list[int]:
    """Pids of Ray workers running a task (Ray titles the process after the task's function)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if (entry / "cmdline").read_bytes().startswith(b"ray::_run_task"):
                    pids.append(int(entry.name))
            except OSError:
                continue
    return pids


def test_two_workers_one_killed_mid_task_give_the_one_process_dataset(tmp_path):
    single = runner.invoke(app, [*ARGS, "--out", str(tmp_path / "one")])
    assert single.exit_code == 0, single.output
    script = "from pipelines.cli import main; import sys; sys.argv = ['safegil'] + sys.argv[1:]; main()"
    proc = subprocess.Popen([sys.executable, "-c", script, *ARGS, "--workers", "2", "--out", str(tmp_path / "ray")],
                            env={**os.environ, "SAFEGIL_QUIET": "1"}, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    deadline, killed = time.monotonic() + 180, None
    while killed is None and proc.poll() is None and time.monotonic() < deadline:
        running = _wave_workers()
        if running:
            time.sleep(0.3)  # let it get into the wave
            killed = running[0]
            with __import__("contextlib").suppress(ProcessLookupError):
                os.kill(killed, signal.SIGKILL)
        time.sleep(0.05)
    output, _ = proc.communicate(timeout=300)
    assert killed is not None, "no Ray worker was seen running a wave"
    assert proc.returncode == 0, output
    assert _files(tmp_path / "one") == _files(tmp_path / "ray")


def test_workers_are_refused_for_on_policy_methods(tmp_path):
    result = runner.invoke(app, ["collect", "--system", "unicycle", "--method", "dagger", "--episodes", "1",
                                 "--workers", "2", "--out", str(tmp_path / "d")])
    assert result.exit_code == 2 and "spread off-policy collections" in result.output
    result = runner.invoke(app, [*ARGS, "--workers", "-1", "--out", str(tmp_path / "n")])
    assert result.exit_code == 2 and "workers=-1 must be >= 0" in result.output


def _without(value, keys=("seconds", "config", "cluster")):
    """metrics.json without what differs between identical runs (wall times) and how it was run."""
    if isinstance(value, dict):
        return {k: _without(v, keys) for k, v in value.items() if k not in keys}
    if isinstance(value, list):
        return [_without(v, keys) for v in value]
    return value


def _invoke(*args) -> None:
    result = runner.invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, result.output


def _train_with_and_without_workers(tmp_path: Path, *flags) -> list[tuple[dict, dict]]:
    """Seeds 0 and 1 trained on a tiny unicycle dataset in one process (tmp_path/one) and on 2 Ray workers
    (tmp_path/ray): (one-process files, Ray files) per seed."""
    _invoke("collect", "--system", "unicycle", "--method", "none", "--episodes", "2", "--max-steps", "20", "--out",
            tmp_path / "data", "--no-record")
    train = ["train", "--dataset", tmp_path / "data", "--seeds", "0,1", *flags]
    _invoke(*train, "--out", tmp_path / "one")
    _invoke(*train, "--workers", "2", "--out", tmp_path / "ray")
    return [tuple(_files(tmp_path / run / f"seed_{seed}") for run in ("one", "ray")) for seed in (0, 1)]


def test_train_and_eval_on_two_workers_give_the_one_process_weights_and_metrics(tmp_path):
    runs = _train_with_and_without_workers(tmp_path, "--steps", "30", "--batch-size", "32")
    for seed, (one, ray) in enumerate(runs):
        assert one.keys() == ray.keys() and any(k.endswith("model.safetensors") for k in one)
        for name in one:  # train_config.json names where its run ended up, the only difference
            expected = one[name].replace(str(tmp_path / "one").encode(), str(tmp_path / "ray").encode())
            assert ray[name] == expected, name
        assert (tmp_path / "ray" / f"seed_{seed}" / "checkpoints" / "last").is_symlink()
    scenes = ["--scenes", "2", "--scene-seed", "0", "--starts", "3", "--max-steps", "20", "--no-record"]
    _invoke("eval", "--policy", tmp_path / "one", "--system", "unicycle", *scenes, "--out", tmp_path / "e1")
    _invoke("eval", "--policy", tmp_path / "one", "--system", "unicycle", *scenes, "--workers", "2",
            "--out", tmp_path / "e2")
    first, second = (json.loads((tmp_path / e / "metrics.json").read_text()) for e in ("e1", "e2"))
    assert first["n_checkpoints"] == 2 and len(first["per_start"]) == 6
    assert _without(first) == _without(second)


def test_the_progress_counts_the_worker_slots_of_live_nodes_only():
    from safegil_data.distributed import alive_worker_slots
    from safegil_data.progress import _Counts

    class Cluster:  # ray.nodes() as Ray reports them: one node lost, one without CPUs
        @staticmethod
        def nodes():
            return [{"Alive": True, "Resources": {"CPU": 2.0}}, {"Alive": False, "Resources": {"CPU": 8.0}},
                    {"Alive": True, "Resources": {"GPU": 1.0}}, {"Alive": True, "Resources": {"CPU": 4.0}}]

    seen = []
    counts = _Counts(lambda c: seen.append(c.workers))
    counts.alive(alive_worker_slots(Cluster))
    assert seen == [", 6 workers alive"]


def test_gail_on_two_workers_trains_the_one_process_weights(tmp_path):
    runs = _train_with_and_without_workers(tmp_path, "--method", "gail", "--env-steps", "512", "--gail-envs", "8")
    for one, ray in runs:
        assert one.keys() == ray.keys()
        for name in one:  # gail.json holds the wall time; train_config.json where its run ended up
            if name == "gail.json":
                assert _without(json.loads(one[name])) == _without(json.loads(ray[name]))
            else:
                assert ray[name] == one[name].replace(str(tmp_path / "one").encode(), str(tmp_path / "ray").encode())
