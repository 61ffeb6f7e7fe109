"""The `safegil` console script: one typer command per stage, each a thin adapter over `pipelines.<stage>.run`."""

from __future__ import annotations

import os

import typer

from pipelines import bench, collect, evaluate, inspect, report, train, verify, view

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # the hub is never contacted unless a push is asked for

app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
                  help="MPC-SafeGIL: safety-guided demonstrations for imitation learning, as LeRobot datasets.")
app.command("collect")(collect.collect_command)
app.command("inspect")(inspect.inspect_command)
app.command("train")(train.train_command)
app.command("eval")(evaluate.eval_command)
app.command("report")(report.report_command)
app.add_typer(verify.cli, name="verify")
app.add_typer(bench.cli, name="bench")
app.command("view", help=view.cli_command_help)(view.view_command)


def main() -> None:
    app()
