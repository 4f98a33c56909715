"""`camnet track status`: the tracking cameras of a network over Zenoh (docs/tracking.md, "The daemon")."""

from __future__ import annotations

from typing import Annotated

import typer

from camnet.cli_daemon import (
    ConnectOption,
    IntervalOption,
    NetworkOption,
    TimeoutOption,
    WatchOption,
    ZenohConfigOption,
)

NAME = "track"
app = typer.Typer(help="Cooperative tracking with PTZ cameras: the status of a tracking network.",
                  no_args_is_help=True)


@app.command("status")
def status_cmd(
    network: NetworkOption = "camnet",
    connect: ConnectOption = [],  # noqa: B006 - typer copies the default
    zenoh_config: ZenohConfigOption = None,
    as_json: Annotated[bool, typer.Option(
        "--json", help="Print every tracking node's status as one JSON document.")] = False,
    watch: WatchOption = False,
    interval_s: IntervalOption = 1.0,
    timeout_s: TimeoutOption = 2.0,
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
