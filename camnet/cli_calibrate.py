"""`camnet calibrate ...`: the central wand solve and scoring against ground truth."""

from __future__ import annotations

from pathlib import Path

import typer

NAME = "calibrate"
app = typer.Typer(help="Wand calibration: solve a network's poses from observations, score against ground truth.",
                  no_args_is_help=True)


@app.command("solve")
def solve_cmd(
    observations: Path = typer.Option(..., "--observations",
                                      help="Observations CSV (camera_id,timestamp,u1,v1,u2,v2)."),
    intrinsics: Path = typer.Option(..., "--intrinsics", help="Intrinsics JSON ({\"cameras\": {id: {...}}})."),
    wand_length_m: float = typer.Option(..., "--wand-length", help="Distance between the wand's LEDs, metres."),
    output: Path = typer.Option(Path("calibration.json"), "--output", "-o", help="Calibration JSON to write."),
    sync_tolerance_s: float = typer.Option(1e-3, "--sync-tolerance-s",
                                           help="Rows whose timestamps differ by less than this are one frame."),
    min_shared_frames: int = typer.Option(8, "--min-shared-frames",
                                          help="Frames with both LEDs two cameras must share to be linked."),
    reference: str = typer.Option(None, "--reference", help="Reference camera (default: the lowest ID)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress display."),
) -> None:
    """Solve every camera's pose in one metric frame from LED-wand observations.

    Pairwise essential matrices (RANSAC, cheirality, wand-length scale) seed a spanning tree of
    cameras; a sparse bundle adjustment over all poses and wand positions, with the wand length exact
    and a robust loss, then rejects outliers and re-solves. Reports per-camera observations used,
    reprojection RMS and outliers, the wand score, and writes 6×6 pose covariances.

    Example: camnet calibrate solve --observations obs.csv --intrinsics intr.json --wand-length 1.0 -o calib.json
    """
    from camnet.calib.solve import SolveOptions, run_solve

    opts = SolveOptions(sync_tolerance_s=sync_tolerance_s, min_shared_frames=min_shared_frames,
                        reference=reference, progress=not quiet)
    report = run_solve(observations, intrinsics, wand_length_m, output, opts)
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
