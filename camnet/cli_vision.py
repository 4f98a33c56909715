"""Top-level `camnet devices`, `camnet capture`, and the groups `camnet wand ...`, `camnet intrinsics ...`."""

from __future__ import annotations

from pathlib import Path

import typer

NAME = None  # merged into the root app
app = typer.Typer()
wand = typer.Typer(help="The LED wand: check the detector live on a camera.", no_args_is_help=True)
intrinsics = typer.Typer(help="Camera intrinsics: calibrate with a board, or import OpenCV / ROS files.",
                         no_args_is_help=True)
app.add_typer(wand, name="wand")
app.add_typer(intrinsics, name="intrinsics")

URL_HELP = ("Camera URL: v4l2:///dev/video0?width=1280&height=720&fps=60&exposure=2000, depthai://<mxid>, "
            "file:///path/clip.mp4?loop=1, mock://wand?scenario=room12&camera=0&seed=1 (see docs/drivers.md).")


def _detector_config(led1: str, led2: str, bright_threshold: int, roi: bool):
    from camnet.vision.colours import parse_colour
    from camnet.vision.detector import DetectorConfig

    return DetectorConfig(led1=parse_colour(led1, where="--led1"), led2=parse_colour(led2, where="--led2"),
                          bright_threshold=bright_threshold, roi=roi)


LED1 = typer.Option("red", "--led1", help="LED 1's colour: red, orange, yellow, green, cyan, blue, violet, "
                    "magenta, or hue:DEGREES.")
LED2 = typer.Option("green", "--led2", help="LED 2's colour (as --led1).")
BRIGHT = typer.Option(200, "--bright-threshold", help="A candidate pixel's brightest channel reaches this (0-255).")
ROI = typer.Option(True, "--roi/--no-roi", help="Follow the wand in small windows between frames (faster).")


@app.command("devices")
def devices_cmd(
    json_out: bool = typer.Option(False, "--json", help="Machine-readable output."),
    depthai: bool = typer.Option(True, "--depthai/--no-depthai", help="Also search for DepthAI (OAK) devices."),
) -> None:
    """List cameras (V4L2 nodes with their product names, DepthAI devices) and serial ports (PTZ heads).

    Each camera line starts with the URL that opens it. Example: camnet devices
    """
    from camnet.vision.commands import run_devices

    typer.echo(run_devices(depthai=depthai, as_json=json_out))


@app.command("capture")
def capture_cmd(
    url: str = typer.Argument(..., help=URL_HELP),
    record: Path = typer.Option(..., "--record", help="Observations CSV to write (camera_id,timestamp,u1,v1,u2,v2)."),
    camera_id: str = typer.Option(None, "--camera-id", help="camera_id column (default: the mock's camera, else 0)."),
    frames: int = typer.Option(None, "--frames", help="Stop after this many frames."),
    duration_s: float = typer.Option(None, "--duration-s", help="Stop after this many seconds."),
    wall_clock: bool = typer.Option(False, "--wall-clock", help="Write monotonic capture stamps as Unix time "
                                    "(for cameras on several NTP/PTP-synced machines)."),
    append: bool = typer.Option(False, "--append", help="Add to an existing file (this camera's old rows are "
                                "replaced, other cameras' kept): one file for the whole network."),
    led1: str = LED1, led2: str = LED2, bright_threshold: int = BRIGHT, roi: bool = ROI,
) -> None:
    """Detect the wand in every frame and record the observations (for `camnet calibrate solve`).

    Timestamps are the frames' capture times in seconds (V4L2/DepthAI: this machine's monotonic clock, or
    Unix time with --wall-clock; mock: the scenario clock). Ctrl-C stops and still writes the file.

    Example: camnet capture "mock://wand?scenario=room12&camera=3&seed=1&frames=300" --record obs.csv --append
    """
    from camnet.vision.commands import LoopOptions, run_capture

    typer.echo(run_capture(url, record, _detector_config(led1, led2, bright_threshold, roi), camera_id=camera_id,
                           loop=LoopOptions(frames, duration_s), wall_clock=wall_clock, append=append))


@wand.command("check")
def wand_check_cmd(
    url: str = typer.Argument(..., help=URL_HELP),
    frames: int = typer.Option(300, "--frames", help="Frames to look at."),
    duration_s: float = typer.Option(None, "--duration-s", help="Or stop after this many seconds."),
    snapshots: Path = typer.Option(Path("wand-check"), "--snapshots", help="Folder for annotated PNG snapshots."),
    every: int = typer.Option(100, "--every", help="Write a snapshot every N frames (plus the first failures)."),
    json_out: bool = typer.Option(False, "--json", help="Machine-readable report."),
    led1: str = LED1, led2: str = LED2, bright_threshold: int = BRIGHT, roi: bool = ROI,
) -> None:
    """Run the wand detector live and report detection rate, frame rate, blob sizes and saturation.

    Snapshots mark each LED (with a zoomed inset) and every rejected blob with the reason, so you can see
    why a frame failed. Example: camnet wand check v4l2:///dev/video0?exposure=1000 --snapshots /tmp/wand
    """
    from camnet.vision.commands import LoopOptions, run_wand_check

    typer.echo(run_wand_check(url, _detector_config(led1, led2, bright_threshold, roi),
                              loop=LoopOptions(frames, duration_s), snapshots=snapshots, every=every,
                              as_json=json_out))


@intrinsics.command("calibrate")
def intrinsics_calibrate_cmd(
    url: str = typer.Argument(..., help=URL_HELP),
    output: Path = typer.Option(Path("intrinsics.json"), "--output", "-o",
                                help="Intrinsics JSON to write (other cameras in it are kept)."),
    camera_id: str = typer.Option("0", "--camera-id", help="Camera ID to store the result under."),
    board: str = typer.Option("chessboard", "--board", help="chessboard or charuco."),
    cols: int = typer.Option(9, "--cols", help="Chessboard: inner corners per row. ChArUco: squares per row."),
    rows: int = typer.Option(6, "--rows", help="Chessboard: inner corners per column. ChArUco: squares per column."),
    square_m: float = typer.Option(0.03, "--square-m", help="Square side in metres."),
    dictionary: str = typer.Option("DICT_5X5_100", "--dictionary", help="ChArUco ArUco dictionary."),
    views: int = typer.Option(25, "--views", help="Distinct board views to collect."),
    max_frames: int = typer.Option(2000, "--max-frames", help="Give up after this many frames."),
) -> None:
    """Calibrate one camera's intrinsics (OpenCV calibrateCamera, k1 k2 p1 p2; k3 = 0) from board views.

    Move the board across the whole image and tilt it; near-duplicate views are skipped.
    Example: camnet intrinsics calibrate v4l2:///dev/video0 --board charuco --cols 8 --rows 6 --square-m 0.03
    """
    from camnet.vision.commands import run_intrinsics_calibrate
    from camnet.vision.intrinsics import BoardSpec

    spec = BoardSpec(board, cols, rows, square_m, dictionary=dictionary)
    typer.echo(run_intrinsics_calibrate(url, spec, output, camera_id=camera_id, views=views, max_frames=max_frames))


@intrinsics.command("import")
def intrinsics_import_cmd(
    path: Path = typer.Argument(..., help="OpenCV FileStorage YAML/XML or ROS camera_info YAML."),
    output: Path = typer.Option(Path("intrinsics.json"), "--output", "-o", help="Intrinsics JSON to write/update."),
    camera_id: str = typer.Option("0", "--camera-id", help="Camera ID to store it under."),
    width: int = typer.Option(None, "--width", help="Image width if the file has no image_width."),
    height: int = typer.Option(None, "--height", help="Image height if the file has no image_height."),
) -> None:
    """Import intrinsics from OpenCV's calibration output or a ROS camera_info file.

    Example: camnet intrinsics import left.yaml --camera-id 3 -o intrinsics.json
    """
    from camnet.vision.commands import run_intrinsics_import

    typer.echo(run_intrinsics_import(path, output, camera_id=camera_id, width=width, height=height))
