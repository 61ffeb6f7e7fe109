"""Staged outputs: nothing lost, nothing half-done, whatever happens while a run works."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from pipelines import report
from safegil_data.errors import SafegilError
from safegil_data.outputs import check_not_overlapping, staged_output

REPO = Path(__file__).resolve().parents[1]


def _hidden(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


def test_a_directory_that_appears_while_working_is_kept_not_deleted(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(SafegilError, match="appeared while this run was working"), staged_output(out) as stage:
        (stage / "result.txt").write_text("mine")
        out.mkdir()
        (out / "precious.txt").write_text("theirs")
    assert (out / "precious.txt").read_text() == "theirs" and not (out / "result.txt").exists()
    assert _hidden(tmp_path) == []


def test_a_second_run_for_the_same_target_fails_at_its_start(tmp_path):
    out = tmp_path / "out"
    with staged_output(out) as stage:
        (stage / "first.txt").write_text("1")
        with pytest.raises(SafegilError, match=rf"another run \(pid {os.getpid()}\) is writing"), \
                staged_output(out, overwrite=True):
            pass
    assert (out / "first.txt").read_text() == "1"


def test_overwrite_replaces_only_the_target(tmp_path):
    out, sibling = tmp_path / "out", tmp_path / "out2"
    out.mkdir()
    (out / "old.txt").write_text("old")
    sibling.mkdir()
    with staged_output(out, overwrite=True) as stage:
        (stage / "new.txt").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == ["new.txt"] and sibling.is_dir()
    assert _hidden(tmp_path) == []


def test_an_existing_output_or_a_file_is_refused_without_touching_it(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(SafegilError, match="already exists; pass --overwrite"), staged_output(out):
        pass
    path = tmp_path / "file"
    path.write_text("x")
    with pytest.raises(SafegilError, match="is a file, not a directory"), staged_output(path, overwrite=True):
        pass
    assert path.read_text() == "x"


@pytest.mark.parametrize("out, given", [("d", "d"), ("d", "d/data"), ("d/data/x", "d/data"), ("d/./data/..", "d")])
def test_an_output_overlapping_an_input_is_refused(tmp_path, out, given):
    (tmp_path / "d" / "data").mkdir(parents=True)
    with pytest.raises(SafegilError, match="overlaps the input"):
        check_not_overlapping(tmp_path / out, [tmp_path / given])
    check_not_overlapping(tmp_path / "elsewhere", [tmp_path / given, None])


_CHILD = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from pipelines._cli import one_line_errors
    from safegil_data.outputs import staged_output

    @one_line_errors
    def work(out):
        with staged_output(Path(out)) as stage:
            (stage / "half.txt").write_text("half")
            print("staged", flush=True)
            time.sleep(60)

    work(sys.argv[1])
""")


def _start_child(out: Path) -> subprocess.Popen:
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(out)], cwd=REPO, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "staged"
    return child


def test_sigterm_unwinds_like_ctrl_c_and_leaves_nothing(tmp_path):
    out = tmp_path / "out"
    child = _start_child(out)
    child.send_signal(signal.SIGTERM)
    assert child.wait(timeout=30) == 143
    assert "terminated: nothing was written" in child.stderr.read()
    assert not out.exists() and _hidden(tmp_path) == []


def test_a_killed_runs_staging_area_is_reported_and_removed_by_the_next_run(tmp_path, capsys):
    out = tmp_path / "out"
    child = _start_child(out)
    with pytest.raises(SafegilError, match="another run"), staged_output(out):  # alive: never touched
        pass
    child.kill()  # SIGKILL: no cleanup runs
    child.wait(timeout=30)
    (stale,) = _hidden(tmp_path)
    assert stale.startswith(".out.partial-") and not out.exists()
    with staged_output(out) as stage:
        (stage / "done.txt").write_text("done")
    assert "removed 1 stale staging area" in capsys.readouterr().err
    assert (out / "done.txt").is_file() and _hidden(tmp_path) == []


def test_two_runs_that_passed_the_start_check_at_once_do_not_both_proceed(tmp_path, monkeypatch):
    import safegil_data.outputs as outputs

    out = tmp_path / "out"
    child = _start_child(out)  # the other run: its area made and locked after our start check saw nothing
    try:
        monkeypatch.setattr(outputs, "claim_staging_areas", lambda *a, **k: [])  # our check ran first
        with pytest.raises(SafegilError, match=rf"another run \(pid {child.pid}\) started writing"), \
                staged_output(out) as stage:
            (stage / "mine.txt").write_text("never")
        (theirs,) = _hidden(tmp_path)  # ours is gone, theirs untouched
        assert (tmp_path / theirs / "out" / "half.txt").read_text() == "half"
    finally:
        child.kill()
        child.wait(timeout=30)


def test_report_reads_only_finished_runs(tmp_path):
    metrics = {"system": "unicycle", "config": {}, "checkpoints": [
        {"method": "none", "demonstrations": 4, "train_seed": 0, "success_rate": 1.0, "collision_rate": 0.0,
         "timeout_rate": 0.0, "mean_min_margin_m": 0.5, "mean_distance_m": 1.0}]}
    for place in ("runs/bc", "runs/.guided.partial-x1y2/guided", ".hidden/bc"):
        (tmp_path / place).mkdir(parents=True)
        (tmp_path / place / "metrics.json").write_text(json.dumps(metrics))
    rows = report.collect_rows(tmp_path / "runs")
    assert [Path(r["source"]).name for r in rows] == ["bc"]


def test_a_slow_start_is_not_mistaken_for_a_dead_run(tmp_path):
    out = tmp_path / "out"
    starting = tmp_path / ".out.partial-abc"  # a run between making its area and locking it
    starting.mkdir()
    with pytest.raises(SafegilError, match="another run"), staged_output(out):
        pass
    old = time.time() - 3600
    os.utime(starting, (old, old))  # an hour without a lock: an old version's leftover
    with staged_output(out):
        pass
    assert out.is_dir() and _hidden(tmp_path) == []


def test_a_dangling_link_at_the_output_is_replaced_with_overwrite(tmp_path):
    out = tmp_path / "out"
    out.symlink_to(tmp_path / "nowhere")
    with pytest.raises(SafegilError, match="already exists"), staged_output(out):
        pass
    with staged_output(out, overwrite=True) as stage:
        (stage / "new.txt").write_text("new")
    assert (out / "new.txt").read_text() == "new" and not out.is_symlink()


def test_an_interruption_between_the_final_moves_puts_the_old_output_back(tmp_path, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("old")
    real_rename = os.rename

    def interrupted(src, dst):
        if Path(src).name == "out" and Path(src).parent != tmp_path:  # the stage moving in: Ctrl-C lands here
            raise KeyboardInterrupt
        return real_rename(src, dst)

    monkeypatch.setattr(os, "rename", interrupted)
    with pytest.raises(KeyboardInterrupt), staged_output(out, overwrite=True) as stage:
        (stage / "new.txt").write_text("new")
    assert (out / "old.txt").read_text() == "old" and _hidden(tmp_path) == []


def test_an_output_a_killed_run_had_moved_aside_comes_back(tmp_path, capsys):
    out = tmp_path / "out"
    stale = tmp_path / ".out.partial-dead"
    (stale / "replaced").mkdir(parents=True)
    (stale / "replaced" / "old.txt").write_text("old")
    (stale / "lock").write_text("12345")  # unlocked: its run is gone
    # back in place, so replacing it needs --overwrite again
    with pytest.raises(SafegilError, match="already exists"), staged_output(out):
        pass
    assert (out / "old.txt").read_text() == "old" and _hidden(tmp_path) == []
