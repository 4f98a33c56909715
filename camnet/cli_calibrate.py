"""`camnet calibrate ...`: the central wand solve, scoring against ground truth and the picture of a calibration
(`status` and `export`, which talk to the live network, are registered from camnet/cli_daemon.py)."""

from __future__ import annotations

from pathlib import Path

import typer

NAME = "calibrate"
app = typer.Typer(help="Wand calibration: solve a network's poses from observations, score them against ground "
                  "truth, draw them; the live network's status and export.", no_args_is_help=True)


@app.command("solve")
def solve_cmd(
    images: list[Path] = typer.Argument(None, help="With --features: the cameras' images (one per camera; the "
                                        "camera id is the file name's trailing number, view_07.png -> 7)."),
    features: bool = typer.Option(False, "--features", help="Calibrate from scene features in IMAGES instead of "
                                  "a wand: poses and focal lengths, no observations or wand length."),
    fov_deg: float = typer.Option(60.0, "--fov-deg", help="With --features: the horizontal field of view the "
                                  "unknown focal lengths start from (deg)."),
    estimate_focal: bool = typer.Option(False, "--estimate-focal", help="Use the --intrinsics' principal point "
                                        "and distortion but estimate every camera's focal length (with "
                                        "--features: from the images; with --observations: from the wand, "
                                        "starting from the file's fx). To choose cameras, mark their entries "
                                        "in the intrinsics file instead (\"estimate\": [\"focal\"])."),
    estimate_principal_point: bool = typer.Option(False, "--estimate-principal-point", help="With "
                                                  "--observations: also estimate the principal point of each "
                                                  "camera whose focal length is estimated."),
    estimate_k1: bool = typer.Option(False, "--estimate-k1", help="With --observations: also estimate the radial "
                                     "distortion k1 of each camera whose focal length is estimated."),
    leave_out_undetermined: bool = typer.Option(False, "--leave-out-undetermined", help="A camera whose "
                                                "intrinsics are to be estimated but the wand does not determine "
                                                "(too few frames, too few links) is left uncalibrated, with the "
                                                "reason, instead of refusing the solve."),
    scale_by: str = typer.Option(None, "--scale-by", help="With --features: A,B,METRES, the known distance "
                                 "between cameras A's and B's centres (else the unit is their first two's)."),
    scale_from: Path = typer.Option(None, "--scale-from", help="With --features: a ground_truth.json whose "
                                    "distance between the two lowest registered cameras fixes the scale "
                                    "(simulated scenes)."),
    observations: Path = typer.Option(None, "--observations",
                                      help="Observations CSV (camera_id,timestamp,u1,v1,u2,v2)."),
    intrinsics: Path = typer.Option(None, "--intrinsics", help="Intrinsics JSON ({\"cameras\": {id: {...}}}); "
                                    "optional with an --initial file that carries the intrinsics (TOML, OpenCV)."),
    wand_length_m: float = typer.Option(None, "--wand-length", help="Distance between the wand's LEDs, metres."),
    output: Path = typer.Option(Path("calibration.json"), "--output", "-o", help="Calibration JSON to write."),
    sync_tolerance_s: float = typer.Option(1e-3, "--sync-tolerance-s",
                                           help="Rows whose timestamps differ by less than this are one frame."),
    min_shared_frames: int = typer.Option(8, "--min-shared-frames",
                                          help="Frames with both LEDs two cameras must share to be linked."),
    reference: str = typer.Option(None, "--reference", help="Reference camera (default: the lowest ID)."),
    initial: Path = typer.Option(None, "--initial", help="A previous calibration to start from: calibration.json "
                                 "(camnet), calibration.toml (anipose / Pose2Sim) or .yaml/.yml/.xml (OpenCV "
                                 "FileStorage). Cameras are matched by id; any world frame and length unit."),
    initial_gate_deg: float = typer.Option(5.0, "--initial-gate-deg", help="With --initial: a camera whose "
                                           "previous pose misses its LED sightings by more than this angle "
                                           "(atan of the median residual / fx) is initialised from its pairs instead."),
    estimate_clock_offsets: bool = typer.Option(False, "--estimate-clock-offsets", help="Free-running cameras: "
                                                "estimate each camera's clock offset from the wand tracks and "
                                                "resample the tracks at common instants. On by itself when the "
                                                "timestamps do not group into shared frames."),
    shared_clock: bool = typer.Option(False, "--shared-clock", help="The timestamps are one clock: never estimate "
                                      "clock offsets."),
    max_clock_offset_s: float = typer.Option(1.0, "--max-clock-offset-s", help="The largest difference of two "
                                             "cameras' clock offsets the search considers (s)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress display."),
) -> None:
    """Solve every camera's pose in one metric frame from LED-wand observations.

    Pairwise essential matrices (RANSAC, cheirality, wand-length scale)
    seed a spanning tree of cameras; a sparse bundle adjustment over all
    poses and wand positions, with the wand length exact and a robust loss,
    then rejects outliers and re-solves. Reports per-camera observations
    used, reprojection RMS and outliers, the wand score, and writes 6×6 pose
    covariances.

    With --initial the previous poses that still fit the observations
    (checked camera by camera, scaled to the wand) start the adjustment in
    place of the pairwise estimates; cameras that moved, or were not in the
    previous file, are placed from their pairs. The notes say which.

    Example: camnet calibrate solve --observations obs.csv --intrinsics intr.json --wand-length 1.0 -o calib.json

    Example: camnet calibrate solve --observations obs.csv --initial calibration.toml --wand-length 1.0

    Focal lengths not known (or only roughly): --estimate-focal for every
    camera, or per camera in the intrinsics file ("estimate": ["focal"], or
    "fov_deg" in place of fx and fy). They are estimated in the adjustment
    with their σ in the report and calibration.json, the intrinsics at the
    solution written to <output stem>.intrinsics.json. Each such camera
    needs 30 frames with both LEDs seen by it and another camera (100 for
    principal point or k1) and links to two cameras or to one whose focal
    length is known; otherwise the solve says what is missing (or, with
    --leave-out-undetermined, leaves that camera uncalibrated).

    Example: camnet calibrate solve --observations obs.csv --intrinsics
    rough_intrinsics.json --wand-length 1.0 --estimate-focal -o calib.json

    With --features, no wand: SIFT features of every image, matches along
    every pair, tracks, incremental registration and a robust bundle
    adjustment with focal length (docs/feature_calibration.md); writes the
    calibration and the estimated intrinsics beside it.

    Example: camnet calibrate solve --features out/courtyard/view_*.png
    --scale-from out/courtyard/ground_truth.json -o calib.json

    Free-running cameras (each on its own clock and frame rate): when the
    timestamps do not group into shared frames, or with
    --estimate-clock-offsets, each camera's clock offset is estimated from
    the wand tracks (a pair search, then refined against the solve), every
    track interpolated at common instants, and the offsets ± σ reported
    (calibration.json: each camera's "clock").

    Example: camnet calibrate solve --observations obs.csv --intrinsics
    intr.json --wand-length 1.0 --estimate-clock-offsets -o calib.json
    """
    from camnet.errors import InputError

    if features:
        from camnet.calib.feature_solve import run_feature_solve

        if observations is not None or wand_length_m is not None or initial is not None:
            raise InputError("--features calibrates from images: --observations, --wand-length and --initial do "
                             "not apply", where="--features")
        if not images:
            raise InputError("--features needs the images to calibrate from (IMAGES...)", where="--features")
        typer.echo(run_feature_solve(list(images), output, intrinsics=intrinsics, fov_deg=fov_deg,
                                     estimate_focal=estimate_focal, scale_by=scale_by, scale_from=scale_from))
        return
    if images:
        raise InputError(f"images given ({images[0]} ...) without --features", where="IMAGES")
    if estimate_focal and intrinsics is None:
        raise InputError("--estimate-focal starts from the intrinsics file's focal lengths: give --intrinsics (or "
                         "mark the entries there, or give \"fov_deg\" for a camera whose focal length is unknown)",
                         where="--estimate-focal")
    if observations is None:
        raise InputError("--observations is required (or --features IMAGES... to calibrate without a wand)",
                         where="--observations")
    if wand_length_m is None:
        raise InputError("--wand-length is required with --observations", where="--wand-length")
    from camnet.calib.solve import SolveOptions, run_solve

    if estimate_clock_offsets and shared_clock:
        raise InputError("--estimate-clock-offsets and --shared-clock contradict each other",
                         where="--shared-clock")
    clock_mode = "estimate" if estimate_clock_offsets else "shared" if shared_clock else "auto"
    opts = SolveOptions(sync_tolerance_s=sync_tolerance_s, min_shared_frames=min_shared_frames,
                        reference=reference, progress=not quiet, initial_gate_deg=initial_gate_deg,
                        leave_out_undetermined=leave_out_undetermined, clock_offsets=clock_mode,
                        max_clock_offset_s=max_clock_offset_s)
    extra = tuple(p for p, on in (("principal_point", estimate_principal_point), ("k1", estimate_k1)) if on)
    report = run_solve(observations, intrinsics, wand_length_m, output, opts, initial,
                       estimate_focal=estimate_focal, estimate_with_focal=extra)
    typer.echo(report)


@app.command("score")
def score_cmd(
    ground_truth: Path = typer.Argument(..., help="ground_truth.json (or any calibration JSON taken as truth)."),
    estimate: Path = typer.Argument(..., help="calibration.json to score."),
    json_out: Path = typer.Option(None, "--json", help="Also write the scores as JSON here."),
) -> None:
    """Translation and rotation errors per camera and RMSE, in the reference camera's frame and after a
    best rigid fit; with covariances, the normalised estimation error squared (NEES)."""
    from camnet.calib.score import run_score

    typer.echo(run_score(ground_truth, estimate, json_out))


@app.command("plot")
def plot_cmd(
    calibration: Path = typer.Argument(..., help="calibration.json (written by `camnet calibrate solve` or "
                                       "`camnet calibrate export`)."),
    output: Path = typer.Option(None, "--output", "-o", help="Picture to write: .png, .pdf or .svg "
                                "(default: the calibration's name with .png)."),
    observations: Path = typer.Option(None, "--observations", help="Observations CSV: adds the wand's points "
                                      "and measures each camera's residuals on them (needs --intrinsics)."),
    intrinsics: Path = typer.Option(None, "--intrinsics", help="Intrinsics JSON: frusta of the real fields of "
                                    "view; needed with --observations."),
    sync_tolerance_s: float = typer.Option(1e-3, "--sync-tolerance-s",
                                           help="With --observations: rows this close in time are one frame "
                                           "(as in `solve`)."),
    title: str = typer.Option(None, "--title", help="Heading of the picture (default: the file and camera "
                              "count)."),
    dpi: int = typer.Option(100, "--dpi", help="Resolution: the picture is 13 × 7 in, 1300 × 700 px at 100."),
) -> None:
    """Draw a calibration for a report or an issue, from files only (no network).

    Left: every camera in the world frame (the reference camera's, black) as
    a frustum with its id and its 2σ position ellipsoid, magnified by the
    factor in the title and coloured by its 1σ position error. Right: each
    camera's reprojection residuals and its 1σ position and rotation errors.

    From the calibration alone the residuals are the file's per-camera
    reprojection_rms_px. With --observations and --intrinsics each frame's
    wand is fitted with the poses held (the solve's adjustment and outlier
    gate): the LED positions show the volume the wand covered, and each
    camera gets its RMS per coordinate (the figure `solve` reports) and its
    median residual length, measured on those observations.

    Example: camnet calibrate plot out/cube50/calibration.json
    --observations out/cube50/observations.csv
    --intrinsics out/cube50/intrinsics.json -o cube50_layout.png
    """
    from camnet.calib.plot import run_plot

    _, report = run_plot(calibration, output, observations, intrinsics, sync_tolerance_s, title, dpi)
    typer.echo(report)


@app.command("frame")
def frame_cmd(
    calibration: Path = typer.Argument(..., help="The calibration to put in the world frame: calibration.json "
                                       "(camnet), calibration.toml (anipose / Pose2Sim) or .yaml/.yml/.xml (OpenCV)."),
    output: Path = typer.Option(..., "--output", "-o", help="Calibration JSON to write, in the world frame."),
    intrinsics: Path = typer.Option(None, "--intrinsics", help="Intrinsics JSON (a calibration.json carries none; "
                                    "replaces a TOML's or YAML's own per camera)."),
    wand_on_floor: list[Path] = typer.Option(None, "--wand-on-floor", help="Observations CSV of the wand lying "
                                             "still on the floor, one file per placement, two or more: the floor "
                                             "is their LEDs' plane; the first file's LED 1 is the origin, its "
                                             "LED 2 is on +x."),
    origin: Path = typer.Option(None, "--origin", help="Observations CSV of LED 1 held on the origin mark (an "
                                "L-frame's corner)."),
    x_point: Path = typer.Option(None, "--x-point", help="Observations CSV of LED 1 on a mark of the +x axis."),
    plane_point: Path = typer.Option(None, "--plane-point", help="Observations CSV of LED 1 on a mark of the xy "
                                     "plane on the +y side (z = x × y)."),
    lowest_wand: Path = typer.Option(None, "--lowest-wand", help="Observations CSV of a wanding session in which "
                                     "the wand stood on the floor, still for a moment, in three or more places off "
                                     "one line: the floor is the plane of those places under all LED positions, up "
                                     "from the cameras' mean image-up."),
    led_height_m: float = typer.Option(0.0, "--led-height-m", help="Height of the LED centres above the floor or "
                                       "mark they touch (the LED's radius; a wand lying on the floor: its LEDs' "
                                       "height), m."),
    tolerance_m: float = typer.Option(0.02, "--tolerance-m", help="--wand-on-floor: the largest distance of a "
                                      "placement's LED from the floor plane, m."),
    floor_flatness_m: float = typer.Option(0.003, "--floor-flatness-m", help="--lowest-wand: the floor's "
                                           "unevenness (RMS, m), added to each LED position's own uncertainty."),
    axis_camera: str = typer.Option(None, "--axis-camera", help="--lowest-wand: the camera whose viewing "
                                    "direction on the floor is +x and below which the origin is (default: the "
                                    "reference camera)."),
    place_frames: int = typer.Option(5, "--place-frames", help="--lowest-wand: frames the wand must stand still "
                                     "on the floor (within 2 cm) for a place; three places are needed."),
    sync_tolerance_s: float = typer.Option(1e-3, "--sync-tolerance-s", help="--lowest-wand: rows this close in "
                                           "time are one frame (as in `solve`)."),
) -> None:
    """Put a calibration in a world frame on the floor: z up, x along an axis
    on the floor, the origin on the floor. Every pose and covariance moves;
    the file's world_frame says how the frame was set, and every export of
    the file (`calibrate export --from`) is in it.

    One of three ways (the observations in the CSV format of `solve`):

    --wand-on-floor A.csv --wand-on-floor B.csv: the wand laid on the floor,
    two or more placements not along one line.

    --origin O.csv --x-point X.csv --plane-point Y.csv: three marks (an
    L-frame), each touched by LED 1.

    --lowest-wand session.csv: the lower envelope of a wanding session in
    which the wand stood still on the floor in three or more places; up from
    the cameras (mounted roughly level); x along the reference camera's view.

    Example: camnet calibrate frame calib.json --intrinsics intr.json
    --wand-on-floor floor1.csv --wand-on-floor floor2.csv -o calib_floor.json
    """
    from camnet.calib.world_frame import run_frame

    typer.echo(run_frame(calibration, output, intrinsics=intrinsics, wand_on_floor=list(wand_on_floor or []),
                         origin=origin, x_point=x_point, plane_point=plane_point, lowest_wand=lowest_wand,
                         led_height_m=led_height_m, tolerance_m=tolerance_m, axis_camera=axis_camera,
                         sync_tolerance_s=sync_tolerance_s, place_frames=place_frames, flatness_m=floor_flatness_m))
