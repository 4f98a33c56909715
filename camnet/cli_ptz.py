"""`camnet ptz ...`: drive a PTZ head over serial VISCA, or emulate one on a pseudo-terminal.

Every head command takes ``--port`` (a device path or pyserial URL: /dev/ttyUSB0, /dev/pts/N,
socket://host:port) and ``--model`` (a profile in configs/ptz/). Angles in degrees: +pan = right, +tilt = up.
"""

from __future__ import annotations

import json
import os

import typer

NAME = "ptz"
app = typer.Typer(
    help="PTZ heads over serial VISCA: move, query, zoom, and a VISCA camera emulator on a pty.\n\n"
    "Example: camnet ptz emulate --model evi-d70   (prints /dev/pts/N), then\n"
    "camnet ptz goto --port /dev/pts/N --model evi-d70 --pan-deg 30 --tilt-deg 10 --hfov-deg 20",
    no_args_is_help=True,
)

PORT_HELP = (
    "Serial device or pyserial URL (/dev/ttyUSB0, /dev/pts/3, socket://127.0.0.1:5678 for raw VISCA over TCP, "
    "viscaip://10.0.0.9:52381 for Sony VISCA over IP). Env: CAMNET_PTZ_PORT."
)
MODEL_HELP = "Camera profile from configs/ptz/ (evi-d70, brc-h700, ptzoptics-g2) or a .toml path."


def _port_opt():
    return typer.Option(None, "--port", "-p", help=PORT_HELP)


def _model_opt():
    return typer.Option("evi-d70", "--model", "-m", help=MODEL_HELP)


def _open(port: str | None, model: str, address: int, baud: int | None):
    from camnet.drivers.ptz.visca_serial import ViscaPtz
    from camnet.errors import InputError

    port = port or os.environ.get("CAMNET_PTZ_PORT")
    if not port:
        raise InputError("no port given (e.g. --port /dev/ttyUSB0 or socket://host:5678)", where="--port")
    return ViscaPtz(port, model, address=address, baud=baud)


ADDRESS = typer.Option(1, "--address", "-a", min=1, max=7, help="VISCA camera address 1..7.")
BAUD = typer.Option(None, "--baud", help="Baud rate (default: the profile's, usually 9600).")


@app.command("models")
def models_cmd() -> None:
    """List the camera profiles in configs/ptz/.

    Example: camnet ptz models
    """
    from camnet.drivers.ptz.profiles import load_profile, profile_names

    for n in profile_names():
        typer.echo(f"{n:14s} {load_profile(n).description}")


@app.command("info")
def info_cmd(
    port: str = _port_opt(),
    model: str = _model_opt(),
    address: int = ADDRESS,
    baud: int = BAUD,
    boot: bool = typer.Option(
        True, "--boot/--no-boot", help="Send AddressSet + IF_Clear first, as controllers do at start-up."
    ),
) -> None:
    """Version inquiry (vendor, model, ROM, sockets) and power state.

    Example: camnet ptz info --port /dev/ttyUSB0 --model evi-d70
    """
    with _open(port, model, address, baud) as ptz:
        v = ptz.boot() if boot else ptz.version()
        typer.echo(
            f"camera {ptz.address} on {ptz.url}: {v}; power {'on' if ptz.power_on() else 'standby'}; "
            f"profile {ptz.profile.name}"
        )
        check = ptz.check_profile()
        if not check.fits:
            typer.echo(f"warning: {check.mismatch()}", err=True)
        if check.unknown_ids:
            typer.echo(f"note: {check.unknown_ids}; profile {ptz.profile.name} is taken from --model", err=True)


@app.command("where")
def where_cmd(
    port: str = _port_opt(),
    model: str = _model_opt(),
    address: int = ADDRESS,
    baud: int = BAUD,
    as_json: bool = typer.Option(False, "--json", help="One JSON object instead of text."),
) -> None:
    """Current pan, tilt (degrees and raw units) and zoom (units, HFOV, focal length in pixels).

    Example: camnet ptz where --port /dev/ttyUSB0 --model evi-d70 --json
    """
    with _open(port, model, address, baud) as ptz:
        pt, z = ptz.position(), ptz.zoom()
    d = {
        "pan_deg": round(pt.pan_deg, 4),
        "tilt_deg": round(pt.tilt_deg, 4),
        "pan_units": pt.pan_units,
        "tilt_units": pt.tilt_units,
        "zoom_units": z.units,
        "hfov_deg": round(z.hfov_deg, 4),
        "focal_px": round(z.focal_px, 2),
    }
    if as_json:
        typer.echo(json.dumps(d))
    else:
        typer.echo(
            f"pan {d['pan_deg']:+.3f} deg ({pt.pan_units}), tilt {d['tilt_deg']:+.3f} deg ({pt.tilt_units}), "
            f"zoom {z.units:#06x} (HFOV {z.hfov_deg:.2f} deg, f {z.focal_px:.1f} px)"
        )


@app.command("goto")
def goto_cmd(
    pan_deg: float = typer.Option(..., "--pan-deg", help="Pan angle in degrees, + = right."),
    tilt_deg: float = typer.Option(..., "--tilt-deg", help="Tilt angle in degrees, + = up."),
    zoom: int = typer.Option(None, "--zoom", help="Zoom position in raw VISCA units (0 = wide)."),
    hfov_deg: float = typer.Option(None, "--hfov-deg", help="Zoom to this horizontal field of view (degrees)."),
    speed_deg_s: float = typer.Option(None, "--speed-deg-s", help="Pan/tilt speed limit (default: fastest)."),
    wait: bool = typer.Option(True, "--wait/--no-wait", help="Wait for the Completion (the move really ended)."),
    port: str = _port_opt(),
    model: str = _model_opt(),
    address: int = ADDRESS,
    baud: int = BAUD,
) -> None:
    """Absolute move to (pan, tilt), optionally zooming at the same time.

    Example: camnet ptz goto --port /dev/ttyUSB0 --model evi-d70 --pan-deg -45 --tilt-deg 10 --hfov-deg 20
    """
    from camnet.errors import InputError

    if zoom is not None and hfov_deg is not None:
        raise InputError("give --zoom or --hfov-deg, not both", where="--zoom/--hfov-deg")
    with _open(port, model, address, baud) as ptz:
        m = ptz.goto(pan_deg, tilt_deg, pan_speed_deg_s=speed_deg_s, tilt_speed_deg_s=speed_deg_s, wait=False)
        z = None
        if zoom is not None or hfov_deg is not None:
            z = ptz.zoom_to(units=zoom, hfov_deg=hfov_deg, wait=False)
        if wait:
            m.wait()
            if z is not None:
                z.wait()
            pt = ptz.position()
            typer.echo(f"at pan {pt.pan_deg:+.3f} deg, tilt {pt.tilt_deg:+.3f} deg after {m.duration_s:.2f} s")
        else:
            typer.echo(f"moving (socket {m.socket})")


@app.command("home")
def home_cmd(port: str = _port_opt(), model: str = _model_opt(), address: int = ADDRESS, baud: int = BAUD) -> None:
    """Move to pan 0, tilt 0 and wait until there.

    Example: camnet ptz home --port /dev/ttyUSB0
    """
    with _open(port, model, address, baud) as ptz:
        m = ptz.home()
        typer.echo(f"home after {m.duration_s:.2f} s")


@app.command("stop")
def stop_cmd(port: str = _port_opt(), model: str = _model_opt(), address: int = ADDRESS, baud: int = BAUD) -> None:
    """Stop pan and tilt now (cancels a pending move if both command sockets are busy).

    Example: camnet ptz stop --port /dev/ttyUSB0
    """
    with _open(port, model, address, baud) as ptz:
        ptz.stop()
        pt = ptz.position()
        typer.echo(f"stopped near pan {pt.pan_deg:+.3f} deg, tilt {pt.tilt_deg:+.3f} deg")


@app.command("zoom")
def zoom_cmd(
    units: int = typer.Option(None, "--units", help="Zoom Direct to raw units (0 = wide)."),
    hfov_deg: float = typer.Option(None, "--hfov-deg", help="Zoom Direct to a horizontal field of view."),
    focal_px: float = typer.Option(
        None,
        "--focal-px",
        help="Zoom Direct to a focal length in pixels (for the profile's image width, or --width-px).",
    ),
    width_px: int = typer.Option(None, "--width-px", help="Image width the focal length refers to."),
    tele: bool = typer.Option(False, "--tele", help="Start zooming in (continuous)."),
    wide: bool = typer.Option(False, "--wide", help="Start zooming out (continuous)."),
    stop: bool = typer.Option(False, "--stop", help="Stop a continuous zoom."),
    speed: int = typer.Option(None, "--speed", min=0, max=7, help="Continuous zoom speed 0 (slow) .. 7 (fast)."),
    port: str = _port_opt(),
    model: str = _model_opt(),
    address: int = ADDRESS,
    baud: int = BAUD,
) -> None:
    """Zoom to units / HFOV / focal length, or continuous tele / wide / stop; no option: print the zoom.

    Example: camnet ptz zoom --port /dev/ttyUSB0 --model evi-d70 --hfov-deg 10
    """
    from camnet.errors import InputError

    chosen = [
        n for n, v in (("--units", units), ("--hfov-deg", hfov_deg), ("--focal-px", focal_px)) if v is not None
    ] + [n for n, v in (("--tele", tele), ("--wide", wide), ("--stop", stop)) if v]
    if len(chosen) > 1:
        raise InputError(
            f"give one of --units, --hfov-deg, --focal-px, --tele, --wide, --stop; got {chosen}",
            where="camnet ptz zoom",
        )
    with _open(port, model, address, baud) as ptz:
        if tele or wide or stop:
            ptz.zoom_drive(0 if stop else 1 if tele else -1, speed).wait()
        elif chosen:
            ptz.zoom_to(units=units, hfov_deg=hfov_deg, focal_px=focal_px, image_width_px=width_px)
        z = ptz.zoom(width_px)
        typer.echo(f"zoom {z.units:#06x}: x{z.magnification:.2f}, HFOV {z.hfov_deg:.2f} deg, f {z.focal_px:.1f} px")


@app.command("emulate")
def emulate_cmd(
    model: str = _model_opt(),
    baud: int = typer.Option(None, "--baud", help="Wire timing on the pty (default: the profile's; 0 = none)."),
    tcp_port: int = typer.Option(
        None,
        "--tcp-port",
        help="Also serve raw VISCA on this TCP port (127.0.0.1; 0 = any free port), as PTZOptics-style VISCA over IP.",
    ),
    udp_port: int = typer.Option(
        None,
        "--udp-port",
        help="Also serve Sony VISCA over IP (UDP, 8-byte header; Sony uses 52381) on this port of 127.0.0.1 "
        "(0 = any free port); the driver reaches it as viscaip://127.0.0.1:PORT.",
    ),
    time_scale: float = typer.Option(
        1.0, "--time-scale", min=0.01, help="Run the camera's motion this many times faster than real time."
    ),
    duration_s: float = typer.Option(
        None, "--duration-s", help="Exit after this many seconds (default: until Ctrl-C)."
    ),
    traffic: bool = typer.Option(False, "--traffic", help="Print every packet received and sent."),
) -> None:
    """Run a VISCA camera emulator on a pseudo-terminal and print its path.

    Point any VISCA client at the printed path (9600 8N1, raw). Example:
    camnet ptz emulate --model evi-d70 --tcp-port 5678 --udp-port 52381
    """
    import signal
    import sys
    import time

    from camnet.drivers.ptz.emulator import ViscaEmulator
    from camnet.drivers.ptz.profiles import load_profile

    prof = load_profile(model)
    stop = {"now": False}

    def _term(*_):
        stop["now"] = True

    signal.signal(signal.SIGTERM, _term)
    with ViscaEmulator(prof, baud=baud, tcp_port=tcp_port, udp_port=udp_port, time_scale=time_scale) as emu:
        typer.echo(emu.port)
        tcp = f", raw VISCA on {emu.tcp_url}" if emu.tcp_url else ""
        tcp += f", Sony VISCA over IP on {emu.udp_url}" if emu.udp_url else ""
        typer.echo(
            f"{prof.name} emulator, camera 1, {emu.baud or 'no'} baud timing{tcp}. "
            f"Try: camnet ptz info --port {emu.port} --model {prof.name}   (Ctrl-C to stop)"
        )
        sys.stdout.flush()
        t_end = None if duration_s is None else time.monotonic() + duration_s
        try:
            while not stop["now"] and (t_end is None or time.monotonic() < t_end):
                time.sleep(0.05)
                while traffic and emu.log:
                    t, direction, data = emu.log.popleft()
                    typer.echo(f"{t:10.4f} {direction:5s} {data.hex(' ')}")
        except KeyboardInterrupt:
            pass
