"""The stages end to end at tiny sizes, through typer's CliRunner."""

import json

import pytest
from typer.testing import CliRunner

from pipelines.cli import app

runner = CliRunner()
TINY_VERIFY = ["verify", "dubins", "--n-states", "300", "--grid", "25", "--accuracy", "low",
               "--samples", "100", "--slice-resolution", "21"]


def invoke(*args):
    return runner.invoke(app, list(args))


@pytest.fixture(scope="module")
def verified(tmp_path_factory):
    out = tmp_path_factory.mktemp("v") / "verify"
    result = invoke(*TINY_VERIFY, "--out", str(out))
    assert result.exit_code == 0, result.output
    return out, result


def test_verify_writes_report_figure_and_recording(verified):
    out, result = verified
    report = json.loads((out / "verify.json").read_text())
    assert report["n_states"] == 300
    # measured on this small grid (25^3, 300 states, N = 100): MSE 0.153, agreement 84.7 %; about 2x margin
    assert report["mse"] <= 0.3 and report["agreement"] >= 0.7
    assert report["settings"]["mppi"]["num_samples"] == 100 and report["settings"]["hj"]["grid_shape"] == [25] * 3
    assert set(report["timings_s"]) >= {"hj_solve_s", "mppi_s", "total_s"}
    assert (out / "verify_slice.png").stat().st_size > 10_000
    assert (out / "verify.rrd").stat().st_size > 1_000
    assert json.loads((out / "config.json").read_text())["n_states"] == 300
    assert "MSE" in result.output


def test_verify_refuses_an_existing_output_without_overwrite(verified):
    out, _ = verified
    before = (out / "verify.json").read_bytes()
    result = invoke(*TINY_VERIFY, "--out", str(out))
    assert result.exit_code == 2
    assert "already exists; pass --overwrite" in result.output
    assert (out / "verify.json").read_bytes() == before


def test_verify_bad_inputs_are_one_line_errors(tmp_path):
    bad_scene = tmp_path / "bad.json"
    bad_scene.write_text('{"obstacles": [{"x": 1, "y": 1}]}')
    cases = [
        (["--scene", str(bad_scene)], "obstacles[0]"),
        (["--scene", str(tmp_path / "missing.json")], "does not exist"),
        (["--d-bar", "1.0"], "d_bar=1.0 must be in [0, omega_max=1.0)"),
        (["--top-k", "500"], "top_k K=500 must be in [1, N=100]"),
        (["--accuracy", "best"], "accuracy='best'"),
    ]
    for extra, fragment in cases:
        result = invoke(*TINY_VERIFY, "--out", str(tmp_path / "o"), *extra)
        assert result.exit_code == 2, (extra, result.output)
        lines = [line for line in result.output.splitlines() if line.strip()]
        assert lines[-1].startswith("error: ") and fragment in lines[-1], result.output
        assert not (tmp_path / "o").exists()


def test_bench_writes_rows_against_pytorch_mppi(tmp_path):
    out = tmp_path / "bench"
    result = invoke("bench", "mppi", "--out", str(out), "--batches", "1,3", "--samples", "64", "--horizon", "5",
                    "--min-time", "0.01", "--variants", "eager,step-loop", "--devices", "cpu", "--mujoco-batches", "2")
    assert result.exit_code == 0, result.output
    report = json.loads((out / "bench_mppi.json").read_text())
    rows = report["rows"]
    assert [(r["batch"], r["variant"]) for r in rows] == [(1, "eager"), (1, "step-loop"), (3, "eager"),
                                                          (3, "step-loop")]
    for row in rows:
        assert row["safegil_states_per_s"] > 0 and row["pytorch_mppi_states_per_s"] > 0
        assert row["speedup"] == pytest.approx(row["safegil_states_per_s"] / row["pytorch_mppi_states_per_s"])
    assert "| cpu | eager | 3 |" in result.output and "| cpu | step-loop | 3 |" in result.output
    (mujoco,) = report["mujoco_rows"]
    assert mujoco["batch"] == 2 and mujoco["raw_rollout_steps_per_s"] > 0
    assert mujoco["physics_steps_per_s"] == pytest.approx(mujoco["sample_steps_per_s"] * 33)
    assert "6-DoF MuJoCo quadrotor" in result.output


def test_bench_bad_batches(tmp_path):
    result = invoke("bench", "mppi", "--out", str(tmp_path / "b"), "--batches", "1,x")
    assert result.exit_code == 2 and "must be comma-separated integers" in result.output


def test_view_without_display_prints_the_command(verified, monkeypatch):
    out, _ = verified
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    result = invoke("view", str(out), "--no-spawn")
    assert result.exit_code == 0 and "verify.rrd" in result.output


def test_view_missing_recordings(tmp_path):
    result = invoke("view", str(tmp_path))
    assert result.exit_code == 2 and "no .rrd recording" in result.output


def test_every_command_has_help():
    for args in (["--help"], ["verify", "dubins", "--help"], ["bench", "mppi", "--help"], ["view", "--help"]):
        result = invoke(*args)
        assert result.exit_code == 0 and "Usage" in result.output


def test_the_listing_help_is_each_commands_own_first_line():
    import importlib

    import typer

    from pipelines.cli import STAGES

    for name, (module, attribute, short) in STAGES.items():
        target = getattr(importlib.import_module(module), attribute)
        own = target.info.help if isinstance(target, typer.Typer) else target.__doc__.strip().splitlines()[0]
        assert " ".join(own.split()) == short, name


def test_the_console_script_lists_commands_without_importing_torch():
    import subprocess
    import sys

    code = ("import sys; from pipelines.cli import build_app; from typer.testing import CliRunner; "
            "r = CliRunner().invoke(build_app(set()), ['--help']); "
            "print(r.exit_code, 'collect' in r.output, 'torch' in sys.modules, 'lerobot' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["0", "True", "False", "False"]
