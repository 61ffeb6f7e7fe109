"""The `safegil` console script: one typer command per stage, each a thin adapter over `pipelines.<stage>.run`."""

from __future__ import annotations

import os
import sys

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # safegil's commands never contact the hub unless a push is asked for

import typer  # noqa: E402

try:  # typer >= 0.24 carries its own click; its usage errors are raised from there
    from typer._click import exceptions as click_errors  # noqa: E402
except ImportError:  # pragma: no cover - older typer on the system click
    from click import exceptions as click_errors  # noqa: E402

from pipelines import bench, collect, evaluate, inspect, push, report, train, verify, view  # noqa: E402


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import version

        typer.echo(f"safegil {version('safegil')}")
        raise typer.Exit()


app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
                  context_settings={"help_option_names": ["-h", "--help"]},
                  help="MPC-SafeGIL: safety-guided demonstrations for imitation learning, as LeRobot datasets.")


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """MPC-SafeGIL: safety-guided demonstrations for imitation learning, as LeRobot datasets."""


app.command("collect")(collect.collect_command)
app.command("inspect")(inspect.inspect_command)
app.command("train")(train.train_command)
app.command("eval")(evaluate.eval_command)
app.command("report")(report.report_command)
app.command("push")(push.push_command)
app.add_typer(verify.cli, name="verify")
app.add_typer(bench.cli, name="bench")
app.command("view", help=view.cli_command_help)(view.view_command)


def main() -> None:
    """The console script: typer's own usage errors become the same one-line `error: ...` (exit 2) as ours."""
    try:
        code = app(standalone_mode=False)
    except click_errors.UsageError as err:
        hint = f" (see: safegil {err.ctx.command_path.partition(' ')[2]} --help)".replace("  ", " ") if err.ctx else ""
        typer.echo(f"error: {err.format_message()}{hint}", err=True)
        sys.exit(2)
    except click_errors.ClickException as err:
        typer.echo(f"error: {err.format_message()}", err=True)
        sys.exit(err.exit_code)
    except (click_errors.Abort, KeyboardInterrupt):
        typer.echo("interrupted: nothing was written", err=True)
        sys.exit(130)
    sys.exit(code if isinstance(code, int) else 0)
