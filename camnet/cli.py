"""The `camnet` command. Each command is a thin wrapper that parses options and calls a plain run_*()
function; heavy modules (OpenCV, Zenoh, SciPy) are imported inside the commands so `--help` stays fast.

Only this entry point configures logging. A CamnetError becomes a one-line message and exit code 2.
"""

from __future__ import annotations

import logging
import os
import sys

import typer

from camnet import __version__
from camnet.errors import CamnetError

app = typer.Typer(
    name="camnet",
    help="Calibrate and steer networks of real cameras: LED-wand calibration (central or online and "
    "distributed over Zenoh), simulation of camera networks, PTZ heads over VISCA.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"camnet {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    verbose: int = typer.Option(0, "--verbose", "-v", count=True, help="More log output (-v info, -vv debug)."),
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
) -> None:
    level = logging.WARNING if verbose == 0 else logging.INFO if verbose == 1 else logging.DEBUG
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def _register() -> None:
    # Sub-command groups live in their own modules (camnet/cli_*.py); each exposes `app` and `NAME`.
    from camnet import cli_calibrate, cli_configs, cli_sim

    for mod in (cli_sim, cli_calibrate, cli_configs):
        app.add_typer(mod.app, name=mod.NAME)
    for optional in ("camnet.cli_ptz", "camnet.cli_vision", "camnet.cli_track", "camnet.cli_daemon",
                     "camnet.cli_certs", "camnet.cli_ui", "camnet.cli_graph"):
        try:
            mod = __import__(optional, fromlist=["app"])
        except ModuleNotFoundError as e:
            if e.name != optional:
                raise
            continue
        if getattr(mod, "NAME", None):
            app.add_typer(mod.app, name=mod.NAME)
        else:  # a module of top-level commands (and groups) merged into the root
            app.registered_commands.extend(mod.app.registered_commands)
            app.registered_groups.extend(mod.app.registered_groups)


_register()


def main(argv: list[str] | None = None) -> None:
    os.environ.setdefault("DEPTHAI_LEVEL", "error")
    try:
        app(args=argv, prog_name="camnet")
    except CamnetError as e:
        typer.echo(f"camnet: error: {e}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        typer.echo("camnet: interrupted", err=True)
        sys.exit(130)


if __name__ == "__main__":
    main()
