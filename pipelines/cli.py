"""The `safegil` console script: one typer command per stage, each a thin adapter over `pipelines.<stage>.run`.

Stage modules import torch, lerobot or JAX, which take seconds; the console script imports only the stage it
runs, so `safegil --help` and `--version` start at once and a stage pays only for its own imports. ``app``
(for tests and embedding) is the whole application with every stage loaded.
"""

from __future__ import annotations

import importlib
import os
import sys

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # safegil's commands never contact the hub unless a push is asked for

import typer  # noqa: E402

try:  # typer >= 0.24 carries its own click; its usage errors are raised from there
    from typer._click import exceptions as click_errors  # noqa: E402
except ImportError:  # pragma: no cover - older typer on the system click
    from click import exceptions as click_errors  # noqa: E402

HELP = "MPC-SafeGIL: safety-guided demonstrations for imitation learning, as LeRobot datasets."
# name -> (module, attribute: a command function or a typer sub-app, the one-line help shown in `safegil --help`)
STAGES = {
    "collect": ("pipelines.collect", "collect_command",
                "Collect demonstrations (paper Algorithm 1) into a LeRobot dataset: the expert's label is `action`."),
    "inspect": ("pipelines.inspect", "inspect_command",
                "Histogram of l(x), frames within 0.2 m, negative forward velocity, terminations: a PNG and a JSON."),
    "train": ("pipelines.train", "train_command",
              "The MLP policy from a dataset: behavior cloning with lerobot's training loop, or GAIL (--method gail)."),
    "eval": ("pipelines.evaluate", "eval_command",
             "Closed-loop rollouts from N starts per scene: success, collision and timeout rates, margins, distance."),
    "report": ("pipelines.report", "report_command",
               "Markdown table (mean ± std over seeds, best seed) and plots of collision and success rates."),
    "edit": ("pipelines.edit", "cli", "Subset or merge datasets, keeping safegil's metadata, card and recording."),
    "push": ("pipelines.push", "push_command",
             "Publish a dataset to the Hugging Face hub with safegil's dataset card (needs HF_HUB_OFFLINE=0 and a "
             "token)."),
    "verify": ("pipelines.verify", "cli", "Check the MPPI disturbance against HJ reachability."),
    "bench": ("pipelines.bench", "cli", "Throughput benchmarks."),
    "view": ("pipelines.view", "view_command",
             "Open an artifact's Rerun recordings (.rrd) in the viewer, or print the command without a display."),
}


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import version

        typer.echo(f"safegil {version('safegil')}")
        raise typer.Exit()


def build_app(load: set[str] | None = None) -> typer.Typer:
    """The CLI with the stages in ``load`` imported (None: all); the others are listed by name and help only."""
    app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
                      context_settings={"help_option_names": ["-h", "--help"]}, help=HELP)

    @app.callback()
    def _root(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                           help="Print the version and exit.")) -> None:
        """MPC-SafeGIL: safety-guided demonstrations for imitation learning, as LeRobot datasets."""

    for name, (module, attribute, short) in STAGES.items():
        if load is None or name in load:
            target = getattr(importlib.import_module(module), attribute)
            if isinstance(target, typer.Typer):
                app.add_typer(target, name=name, help=short)
            else:
                app.command(name, help=target.__doc__ or short, short_help=short)(target)
        else:
            app.command(name, help=short, short_help=short, add_help_option=False,
                        context_settings={"ignore_unknown_options": True, "allow_extra_args": True})(_unloaded)
    return app


def _unloaded() -> None:  # pragma: no cover - main() loads the stage it runs
    raise typer.Exit(1)


def __getattr__(name: str):
    if name == "app":
        return build_app()
    raise AttributeError(name)


def _requested(argv: list[str]) -> set[str]:
    """The stage named on the command line, if any (the first word that is not an option)."""
    words = [a for a in argv if not a.startswith("-")]
    return {words[0]} if words and words[0] in STAGES else set()


def main() -> None:
    """The console script: typer's own usage errors become the same one-line `error: ...` (exit 2) as ours."""
    app = build_app(_requested(sys.argv[1:]))
    try:
        code = app(standalone_mode=False)
    except click_errors.NoArgsIsHelpError as err:  # a bare `safegil` or `safegil bench`: the help, as usual
        typer.echo(err.ctx.get_help() if err.ctx else HELP)
        sys.exit(0)
    except click_errors.UsageError as err:
        hint = f" (see: safegil {err.ctx.command_path.partition(' ')[2]} --help)".replace("  ", " ") if err.ctx else ""
        typer.echo(f"error: {err.format_message()}{hint}", err=True)
        sys.exit(2)
    except click_errors.ClickException as err:
        typer.echo(f"error: {err.format_message()}", err=True)
        sys.exit(err.exit_code)
    except (typer.Abort, KeyboardInterrupt):
        typer.echo("interrupted: nothing was written", err=True)
        sys.exit(130)
    sys.exit(code if isinstance(code, int) else 0)
