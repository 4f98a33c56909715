"""`camnet ui`: the operator's live web page of a network (docs/ui.md). `NAME = None`: merged into the root app."""

from __future__ import annotations

import signal
import threading
from typing import Annotated

import typer

from camnet.cli_daemon import ConnectOption, NetworkOption, TimeoutOption, ZenohConfigOption

NAME = None
app = typer.Typer()

DEFAULT_PORT = 8470


@app.command("ui")
def ui_cmd(
    network: NetworkOption = "camnet",
    connect: ConnectOption = [],  # noqa: B006 - typer copies the default
    zenoh_config: ZenohConfigOption = None,
    host: Annotated[str, typer.Option("--host", help="Address to serve the page on. The default is this machine "
                                      "only; 0.0.0.0 serves it to the LAN (the page is read-only, with no "
                                      "login).")] = "127.0.0.1",
    port: Annotated[int, typer.Option("--port", "-p", help="TCP port of the page (0: any free port).")
                    ] = DEFAULT_PORT,
    interval_s: Annotated[float, typer.Option("--interval", help="Seconds between status polls (the page is "
                                              "pushed each one).")] = 1.0,
    timeout_s: TimeoutOption = 2.0,
    gone_after_s: Annotated[float, typer.Option("--gone-after", help="Seconds without a status reply after which "
                                                "a node is shown gone (a daemon whose liveliness token goes is "
                                                "shown gone at once).")] = 3.0,
    track_cameras: Annotated[str, typer.Option("--track-cameras", help="The tracking cameras' mounting, as the "
                                               "daemons' tracking.cameras: \"ucr3\" or a camnet.ptz_cameras/1 "
                                               "file; draws their fields of view in the top view.")] = "ucr3",
) -> None:
    """A live web page of a running network, served on this machine: the cameras in 3-D (frusta, 2σ position
    ellipsoids, the reference), each camera's state, each image's wand coverage and where to wave next, the
    radio and vision graphs with the roles, σ over time, and a top view of the targets when the daemons track.

    It joins the network read-only, as `camnet calibrate status` does: every --interval seconds it asks each
    node's status, and it watches their liveliness, so a daemon that stops is shown gone within a second.
    The page needs nothing from the internet (plotly.js comes from the installed plotly package). Open the
    address it prints; Ctrl-C stops it.

    Example: camnet ui --network lab --connect tcp/192.0.2.10:7447 --port 8470
    """
    from camnet.errors import InputError
    from camnet.status import operator_session
    from camnet.ui.server import OperatorUi

    if interval_s <= 0 or timeout_s <= 0 or gone_after_s <= 0:
        raise InputError("--interval, --timeout and --gone-after must be > 0", where="--interval")
    if not 0 <= port <= 65535:
        raise InputError(f"must be 0..65535, found {port}", where="--port")
    session = operator_session(list(connect) or None, str(zenoh_config) if zenoh_config else None)
    ui = OperatorUi(network, session, host=host, port=port, interval_s=interval_s, timeout_s=timeout_s,
                    gone_after_s=gone_after_s, track_cameras=track_cameras)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        ui.start()
        typer.echo(f"camnet ui: network {network!r} at {ui.url}  (Ctrl-C stops)")
        while not stop.wait(0.5):
            pass
    finally:
        ui.close()
