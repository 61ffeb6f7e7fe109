"""Long collections survive a crash: kill -9 midway, then the same command with --resume gives the same dataset."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from pipelines.cli import app

runner = CliRunner()
ARGS = ["collect", "--system", "unicycle", "--method", "mpc-safegil", "--episodes", "5", "--batch-size", "1",
        "--seed", "3", "--samples", "32", "--horizon", "8", "--top-k", "4"]


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_kill_9_midway_then_resume_gives_the_same_dataset(tmp_path):
    full = runner.invoke(app, [*ARGS, "--out", str(tmp_path / "full")])
    assert full.exit_code == 0, full.output
    out = tmp_path / "killed"
    script = "from pipelines.cli import main; import sys; sys.argv = ['safegil'] + sys.argv[1:]; main()"
    proc = subprocess.Popen([sys.executable, "-c", script, *ARGS, "--out", str(out)],
                            env={**os.environ, "SAFEGIL_QUIET": "1"}, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob(".killed.partial-*/journal/episode-*.pkl")) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the collection finished before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    (area,) = tmp_path.glob(".killed.partial-*")
    kept = len(list((area / "journal").glob("episode-*.pkl")))
    assert 1 <= kept < 5 and not out.exists()

    plain = runner.invoke(app, [*ARGS, "--out", str(out)])
    assert plain.exit_code == 2 and "pass --resume to continue from them" in plain.output
    assert area.is_dir() and len(list((area / "journal").glob("episode-*.pkl"))) == kept  # neither used nor deleted

    other = runner.invoke(app, [*ARGS[:-1], "5", "--out", str(out), "--resume"])  # a different top K
    assert other.exit_code == 2 and "other settings (adversary.top_k: 4 then, 5 now)" in other.output

    resumed = runner.invoke(app, [*ARGS, "--out", str(out), "--resume"])
    assert resumed.exit_code == 0, resumed.output
    assert not list(tmp_path.glob(".killed.*"))
    a, b = _files(tmp_path / "full"), _files(out)
    assert a.keys() == b.keys()
    differ = {name for name in a if a[name] != b[name]}
    assert differ <= {"safegil/summary.json", "safegil/recording.rrd"}  # wall time; the recording's chunk order
    rerun = Path(sys.executable).with_name("rerun")
    same = subprocess.run([str(rerun), "rrd", "compare", "--unordered", str(tmp_path / "full/safegil/recording.rrd"),
                           str(out / "safegil/recording.rrd")], capture_output=True, text=True)
    assert same.returncode == 0, same.stderr


def test_resume_without_a_killed_run_starts_fresh_and_is_refused_for_on_policy_methods(tmp_path):
    fresh = runner.invoke(app, [*ARGS[:6], "2", *ARGS[7:], "--out", str(tmp_path / "d"), "--resume", "--no-record"])
    assert fresh.exit_code == 0, fresh.output
    dagger = runner.invoke(app, ["collect", "--system", "unicycle", "--method", "dagger", "--episodes", "1", "--out",
                                 str(tmp_path / "g"), "--resume"])
    assert dagger.exit_code == 2 and "--resume continues off-policy collections" in dagger.output


@pytest.mark.parametrize("sig", [signal.SIGTERM])
def test_an_interrupted_run_keeps_its_finished_episodes_for_resume(tmp_path, sig):
    script = "from pipelines.cli import main; import sys; sys.argv = ['safegil'] + sys.argv[1:]; main()"
    proc = subprocess.Popen([sys.executable, "-c", script, *ARGS, "--out", str(tmp_path / "t"), "--no-record"],
                            env={**os.environ, "SAFEGIL_QUIET": "1"}, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob(".t.partial-*/journal/episode-*.pkl")) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None
    proc.send_signal(sig)
    _, err = proc.communicate()
    assert proc.returncode == 143 and "rerun with --resume" in err, err[-3000:]
    (area,) = tmp_path.glob(".t.partial-*")
    assert list((area / "journal").glob("episode-*.pkl")) and not (tmp_path / "t").exists()
