"""`camnet track status`: the tracking cameras of a network over Zenoh (docs/tracking.md, "The daemon")."""

from __future__ import annotations

from pathlib import Path

import typer

NAME = "track"
app = typer.Typer(help="Cooperative tracking with PTZ cameras: the status of a tracking network.",
                  no_args_is_help=True)

_CONNECT_HELP = ("Zenoh endpoint of any daemon or router of the network (repeat for several), e.g. "
                 "tcp/127.0.0.1:7447 (or give --zenoh-config).")


@app.command("status")
def status_cmd(
    network: str = typer.Option("camnet", "--network", "-n", help="Network name (node.network in the configs)."),
    connect: list[str] = typer.Option([], "--connect", help=_CONNECT_HELP),
    zenoh_config: Path = typer.Option(None, "--zenoh-config", help="Zenoh JSON5 config for the operator session."),
    as_json: bool = typer.Option(False, "--json", help="Print every tracking node's status as one JSON document."),
    watch: bool = typer.Option(False, "--watch", "-w", help="Refresh every --interval seconds until Ctrl-C."),
    interval_s: float = typer.Option(1.0, "--interval", help="Seconds between refreshes with --watch."),
    timeout_s: float = typer.Option(2.0, "--timeout", help="Seconds to wait for the nodes' replies."),
) -> None:
    """Every tracking camera of a network: the image it is at, its head's setting reached and commanded, what it
    serves (tracking, or imaging which target) and the targets in its view; then the targets with their position,
    velocity and uncertainty.

    Example: camnet track status --network lab --connect tcp/192.0.2.10:7447 --watch
    """
    from camnet.cli_daemon import status_view
    from camnet.status import render_track_tables

    def tracking_only(snap: dict) -> dict:
        return {**snap, "nodes": {n: s for n, s in snap["nodes"].items() if s.get("tracking")}}

    status_view(network, connect, zenoh_config, as_json, watch, interval_s, timeout_s, tracking_only,
                render_track_tables)
