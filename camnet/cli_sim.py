"""`camnet sim ...`: synthetic worlds and simulated camera networks."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

NAME = "sim"
app = typer.Typer(help="Simulated camera networks: scenarios (synthetic worlds) and runs of the node logic.",
                  no_args_is_help=True)


@app.command("scenario")
def scenario_cmd(
    name: str = typer.Argument(..., help="Scenario name from configs/scenarios/ (e.g. cube50, room12) "
                               "or a .toml path."),
    out: Path = typer.Option(..., "--out", "-o", help="Directory to write observations.csv, intrinsics.json, "
                             "ground_truth.json into (created)."),
    seed: int = typer.Option(0, "--seed", "-s", help="Random seed: the same seed gives the same files."),
    duration_s: float = typer.Option(None, "--duration-s", help="Override the scenario's duration (s)."),
    drop_rate: float = typer.Option(None, "--drop-rate", help="Fraction of LED sightings dropped."),
    reflection_rate: float = typer.Option(None, "--reflection-rate",
                                          help="Fraction of rows with one LED replaced by a stray blob nearby."),
    swap_rate: float = typer.Option(None, "--swap-rate",
                                    help="Fraction of rows with the two LEDs' identities swapped."),
    focal_error_pct: float = typer.Option(None, "--focal-error-pct", help="Also write intrinsics_guess.json: "
                                          "every focal length off by exactly ± this percentage (sign per camera "
                                          "from the seed), marked for `calibrate solve` to estimate."),
) -> None:
    """Write a synthetic world's observations, intrinsics and ground truth.

    Example: camnet sim scenario cube50 --seed 0 --out out/cube50

    Example (focal lengths to estimate): camnet sim scenario room12 --focal-error-pct 20 --out out/room12
    """
    from camnet.sim.run_scenario import run_scenario

    overrides = {}
    if duration_s is not None:
        overrides["wand.duration_s"] = duration_s
    for key, v in (("drop_rate", drop_rate), ("reflection_rate", reflection_rate), ("swap_rate", swap_rate)):
        if v is not None:
            overrides[f"realism.{key}"] = v
    summary = run_scenario(name, seed=seed, out_dir=out, overrides=overrides, focal_error_pct=focal_error_pct)
    typer.echo(summary)


@app.command("scene")
def scene_cmd(
    kind: Annotated[str, typer.Argument(
        help="building (two to four blocks seen from a ring around them and close in front of their facades), "
             "room (a hall with furniture seen from cameras along its walls) or courtyard (facades around an open "
             "square, cameras in the square and at its edges).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Directory to write view_XX.png, intrinsics.json and "
                                      "ground_truth.json into (created).")],
    views: Annotated[int, typer.Option("--views", "-n", help="Cameras (images); 20-60 give a connected, far from "
                                       "complete vision graph.")] = 24,
    seed: Annotated[int, typer.Option("--seed", "-s", help="Random seed: the same seed gives the same files.")] = 0,
    width: Annotated[int, typer.Option("--width", help="Image width (px).")] = 640,
    height: Annotated[int, typer.Option("--height", help="Image height (px).")] = 480,
    noise_sigma: Annotated[float, typer.Option("--noise-sigma", help="Sensor noise (grey levels, 1σ).")] = 2.0,
) -> None:
    """Write a textured multi-view scene: the cameras' images, their intrinsics (each its own focal length,
    principal point and distortion) and the ground truth (poses, the true vision graph), as docs/scenes.md says.

    Example: camnet sim scene courtyard --views 30 --seed 1 --out out/courtyard

    Then score a calibration of the images against the truth:
    camnet calibrate score out/courtyard/ground_truth.json calibration.json
    """
    import time

    from camnet.world.textured import graph_summary, image_name, make_scene, true_vision_graph, write_scene

    t0 = time.perf_counter()
    scene = make_scene(kind, views, seed, width=width, height=height)
    write_scene(scene, out, noise_sigma=noise_sigma)
    typer.echo(f"wrote {out}: {views} views ({image_name(0, views)} … {image_name(views - 1, views)}, "
               f"{width}×{height}), intrinsics.json, ground_truth.json in {time.perf_counter() - t0:.1f} s; true "
               f"vision graph: {graph_summary(views, true_vision_graph(scene))}")


@app.command("graph")
def graph_cmd(
    scene: Annotated[str, typer.Option("--scene", help="Textured scene kind: building, room or courtyard "
                                       "(docs/scenes.md).")] = "courtyard",
    views: Annotated[int, typer.Option("--views", "-n", help="Cameras (nodes).")] = 20,
    seed: Annotated[int, typer.Option("--seed", "-s", help="Scene and radio seed.")] = 0,
    range_m: Annotated[float | None, typer.Option("--range-m", help="Radio range (m); default: the whole "
                                                  "scene, one hop between any two nodes.")] = None,
    width: Annotated[int, typer.Option("--width", help="Image width (px).")] = 640,
    height: Annotated[int, typer.Option("--height", help="Image height (px).")] = 480,
    fov_deg: Annotated[float, typer.Option("--fov-deg", help="Field of view the unknown focal lengths start "
                                           "from (deg).")] = 60.0,
    variant: Annotated[str, typer.Option("--bp", help="Belief propagation: full or diagonal.")] = "full",
    central: Annotated[bool, typer.Option("--central/--no-central", help="Also run the central feature solve "
                                          "on the same images (the baseline).")] = True,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Directory for graph.json (created).")] = None,
) -> None:
    """The distributed vision-graph calibration on the simulated radio: each camera broadcasts its feature
    digest, decides its vision-graph edges, calibrates its cluster and refines it by belief propagation with the
    clusters it overlaps (docs/feature_calibration.md); prints the graph's P_d / P_fa, bits per node by kind,
    errors against the truth (distributed and central), reprojection, consistency before and after BP, and
    run times; writes them as JSON with --out.

    Example: camnet sim graph --scene courtyard --views 20 --seed 0 --out out/graph
    """
    import json

    from camnet.calib.formats import atomic_write_json
    from camnet.errors import InputError
    from camnet.sim.graph import format_report, run_graph
    from camnet.sim.network import _jsonable
    from camnet.vision.bp import VARIANTS
    from camnet.vision.graph_brain import GraphConfig

    if variant not in VARIANTS:
        raise InputError(f"expected one of {', '.join(VARIANTS)}, found {variant!r}", where="--bp")
    if views < 3:
        raise InputError(f"a vision-graph calibration needs at least 3 cameras, found {views}", where="--views")
    if range_m is not None and not range_m > 0:
        raise InputError(f"--range-m must be > 0, found {range_m}", where="--range-m")
    r = run_graph(scene, views, seed, width=width, height=height, range_m=range_m, fov_deg=fov_deg,
                  config=GraphConfig(fov_deg=fov_deg, bp_variant=variant), central=central,
                  progress=lambda m: typer.echo(m, err=True))
    typer.echo(format_report(r))
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        data = {"format": "camnet.sim_graph/1", "summary": r.summary, "per_camera": r.per_camera,
                "bits_sent_per_node": r.per_node_bits}
        atomic_write_json(out / "graph.json", json.loads(json.dumps(_jsonable(data))))
        typer.echo(f"wrote {out / 'graph.json'}")


@app.command("list")
def list_cmd() -> None:
    """List the scenarios in configs/scenarios/."""
    from camnet.world.scenarios import load_scenario_config, scenario_names

    names = scenario_names()
    width = max(len(n) for n in names)
    for n in names:
        typer.echo(f"{n:{width}s}  {load_scenario_config(n).description}")


# --------------------------------------------------------------------------------------------
# Simulated networks running the pure node: `run` and `compare`.
# --------------------------------------------------------------------------------------------
_APPROACH_HELP = ("p2p (online peer-to-peer, statistically sound), faithful (the paper's Alg. 1-3 as written), "
                  "centralized (base station solves), offline (collect all, then calibrate), cluster (cluster-based: "
                  "heads calibrate their members, members' receivers off), cluster-faithful (cluster-based with "
                  "the paper's local calibration and WRLS), or all; a scenario with wand.count > 1 (cube50x2) "
                  "needs a cluster approach")


def _load_dataset(scenario, seed, duration_s, observations, intrinsics, ground_truth, wand_length):
    from camnet.errors import InputError
    from camnet.sim.network import dataset_from_files, dataset_from_scenario

    files = [observations, intrinsics, ground_truth]
    if any(f is not None for f in files):
        if not all(f is not None for f in files) or wand_length is None:
            raise InputError("a replay needs --observations, --intrinsics, --ground-truth and --wand-length together",
                             where="camnet sim run")
        return dataset_from_files(observations, intrinsics, ground_truth, wand_length)
    overrides = {} if duration_s is None else {"wand.duration_s": duration_s}
    return dataset_from_scenario(scenario, seed, overrides)


def _run_many(approaches, ds, radio, node, steps, settle_s, sample_s, seed, out, progress, workers=1):
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from camnet.sim.network import RunOptions, run_network, write_run
    from camnet.sim.plots import write_figures

    results = []
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[sim]}"),
                  TimeElapsedColumn(), disable=not progress, transient=False) as bar:
        for a in approaches:
            task = bar.add_task(f"{a:12s}", total=1.0, sim="")

            def cb(t, total, _a, task=task):
                bar.update(task, completed=t / max(total, 1e-9), sim=f"{t:7.1f} / {total:.0f} s simulated")

            opts = RunOptions(approach=a, radio=radio, node=node, steps=steps, settle_s=settle_s,
                              sample_s=sample_s, seed=seed, workers=workers)
            r = run_network(ds, opts, progress=cb)
            write_run(r, out / a if len(approaches) > 1 else out)
            results.append(r)
    write_figures(results, out)
    return results


def _table(results) -> str:
    lines = [f"{'approach':12s} {'calibrated':>10s} {'t RMSE mm':>10s} {'R RMSE deg':>10s} {'bits sent':>12s} "
             f"{'bits recv':>12s} {'max mem KiB':>11s} {'steps/s':>8s}"]
    for r in results:
        s = r.summary
        t = s.get("translation_rmse_m")
        rr = s.get("rotation_rmse_deg")
        lines.append(f"{r.approach:12s} {s['cameras_calibrated']:>5d}/{s['cameras']:<4d} "
                     f"{'-' if t is None else f'{1000 * t:10.1f}':>10s} {'-' if rr is None else f'{rr:10.3f}':>10s} "
                     f"{s['bits_sent']:12d} {s['bits_received']:12d} {s['max_peak_memory_bytes'] / 1024:11.1f} "
                     f"{s['steps_per_s']:8.1f}")
    return "\n".join(lines)


def _radio(radio_config, range_m, loss, latency_s, jitter_s):
    from camnet.transport.memory import load_radio_config

    return load_radio_config(radio_config).with_overrides(range_m=range_m, loss=loss, latency_s=latency_s,
                                                          jitter_s=jitter_s)


_WORKERS_HELP = ("Processes to spread the nodes over (the results do not depend on it; each worker holds its "
                 "nodes, so memory grows with it). 1: the simulator's own process.")
_NODE_PARAM_HELP = ("A node parameter by its dotted key, KEY=VALUE in TOML syntax, repeatable "
                    "(docs/node_parameters.md), e.g. --node-param factors.enabled=false; the baselines' "
                    "baseline.KEY (baseline.sink=3).")


def _node_params(pairs: list[str] | None, approaches: list[str], pair_capacity: int | None = None) -> dict:
    """Node parameter overrides from repeated --node-param KEY=VALUE (VALUE in TOML syntax: true, 5, 0.5, "x"; a
    bare word is taken as a string), checked against every approach of the run before anything runs."""
    import tomllib

    from camnet.errors import ConfigError, InputError
    from camnet.sim.nodes import sim_configs

    out: dict = {} if pair_capacity is None else {"pairs.capacity": pair_capacity}
    for pair in pairs or []:
        key, sep, text = (x.strip() for x in pair.partition("="))
        if not sep or not key or not text:
            raise InputError(f"{pair!r} is not KEY=VALUE (e.g. factors.enabled=false)", where="--node-param")
        if key in ("approach", "wand_length_m"):
            raise InputError(f"{key} is set by --approach and the scenario's wand, not here", where="--node-param")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        out[key] = value
    for a in approaches:
        try:
            sim_configs(a, {"wand_length_m": 1.0, **out})
        except ConfigError as e:
            raise InputError(str(e), where="--node-param") from None
    return out


def _check_approaches(approach: str) -> list[str]:
    from camnet.errors import InputError
    from camnet.sim.nodes import SIM_APPROACHES

    if approach == "all":
        return list(SIM_APPROACHES)
    names = [a.strip() for a in approach.split(",") if a.strip()]
    bad = [a for a in names if a not in SIM_APPROACHES]
    if bad or not names:
        raise InputError(f"unknown approach {', '.join(bad) or approach!r}; expected {_APPROACH_HELP}",
                         where="--approach")
    return names


@app.command("run")
def run_cmd(
    out: Annotated[Path, typer.Option(
        "--out", "-o", help="Directory for calibration.json, metrics.json and figures.")],
    scenario: Annotated[str, typer.Option(
        "--scenario", help="Scenario name or .toml path (ignored for a replay).")] = "cube50",
    approach: Annotated[str, typer.Option(
        "--approach", "-a", help=_APPROACH_HELP + "; comma-separate several.")] = "p2p",
    seed: Annotated[int, typer.Option(
        "--seed", "-s", help="Seed of the scenario and of the radio (loss, jitter).")] = 0,
    steps: Annotated[int | None, typer.Option("--steps", help="Run only the first N wand frames.")] = None,
    duration_s: Annotated[float | None, typer.Option(
        "--duration-s", help="Override the scenario's wand duration (s).")] = None,
    range_m: Annotated[float | None, typer.Option(
        "--range-m", help="Radio range (m); default from configs/radio.toml (10 m).")] = None,
    loss: Annotated[float | None, typer.Option("--loss", help="Message loss probability per link, e.g. 0.2.")] = None,
    latency_s: Annotated[float | None, typer.Option("--latency-s", help="Radio latency (s).")] = None,
    jitter_s: Annotated[float | None, typer.Option(
        "--jitter-s", help="Extra random delay U(0, j) per delivery (s).")] = None,
    radio_config: Annotated[Path | None, typer.Option(
        "--radio-config", help="Radio TOML (default configs/radio.toml).")] = None,
    settle_s: Annotated[float, typer.Option("--settle-s", help="Simulated seconds after the last frame.")] = 30.0,
    sample_s: Annotated[float, typer.Option("--sample-s", help="Metrics sampling period (simulated s).")] = 10.0,
    pair_capacity: Annotated[int | None, typer.Option(
        "--pair-capacity", help="p2p: frames kept per pair edge (memory bound).")] = None,
    node_param: Annotated[list[str] | None, typer.Option("--node-param", help=_NODE_PARAM_HELP)] = None,
    observations: Annotated[Path | None, typer.Option("--observations", help="Replay: observations CSV.")] = None,
    intrinsics: Annotated[Path | None, typer.Option("--intrinsics", help="Replay: intrinsics JSON.")] = None,
    ground_truth: Annotated[Path | None, typer.Option(
        "--ground-truth", help="Replay: ground truth JSON (places the nodes).")] = None,
    wand_length: Annotated[float | None, typer.Option("--wand-length", help="Replay: LED distance (m).")] = None,
    workers: Annotated[int, typer.Option("--workers", "-j", min=1, help=_WORKERS_HELP)] = 1,
    progress: Annotated[bool, typer.Option("--progress/--no-progress", help="Show a progress bar.")] = True,
) -> None:
    """Run the camera nodes on a simulated radio network and write the network's calibration, metrics and the
    paper's figures (RMSE over time, cameras calibrated, bits, memory).

    Example: camnet sim run --scenario cube50 --approach p2p --steps 1200 --out out/p2p

    The pose graph alone, without the factor solve: add --node-param factors.enabled=false

    Cluster-based, two wands at once: camnet sim run --scenario cube50x2 --approach cluster --out out/x2

    Replay a recorded data set through the online approaches, in observation-time order:
    camnet sim run --approach p2p --observations obs.csv --intrinsics intr.json --ground-truth gt.json
    --wand-length 0.5 --out out/replay
    """
    approaches = _check_approaches(approach)
    ds = _load_dataset(scenario, seed, duration_s, observations, intrinsics, ground_truth, wand_length)
    radio = _radio(radio_config, range_m, loss, latency_s, jitter_s)
    node = _node_params(node_param, approaches, pair_capacity)
    results = _run_many(approaches, ds, radio, node, steps, settle_s, sample_s, seed, out, progress, workers)
    typer.echo(_table(results))
    typer.echo(f"wrote {out}")


@app.command("compare")
def compare_cmd(
    out: Annotated[Path, typer.Option("--out", "-o", help="Directory: one sub-directory per approach + figures.")],
    scenario: Annotated[str, typer.Option("--scenario", help="Scenario name or .toml path.")] = "cube50",
    approach: Annotated[str, typer.Option(
        "--approach", "-a", help=_APPROACH_HELP + "; comma-separate several.")] = "all",
    seed: Annotated[int, typer.Option("--seed", "-s", help="Seed of the scenario and of the radio.")] = 0,
    steps: Annotated[int | None, typer.Option("--steps", help="Run only the first N wand frames.")] = None,
    duration_s: Annotated[float | None, typer.Option(
        "--duration-s", help="Override the scenario's wand duration (s).")] = None,
    range_m: Annotated[float | None, typer.Option("--range-m", help="Radio range (m).")] = None,
    loss: Annotated[float | None, typer.Option("--loss", help="Message loss probability per link.")] = None,
    settle_s: Annotated[float, typer.Option("--settle-s", help="Simulated seconds after the last frame.")] = 30.0,
    node_param: Annotated[list[str] | None, typer.Option("--node-param", help=_NODE_PARAM_HELP)] = None,
    workers: Annotated[int, typer.Option("--workers", "-j", min=1, help=_WORKERS_HELP)] = 1,
    progress: Annotated[bool, typer.Option("--progress/--no-progress", help="Show a progress bar.")] = True,
) -> None:
    """Run several approaches on the same trajectory and radio, and put them side by side (table + figures).

    Example: camnet sim compare --scenario cube50 --steps 1200 --out out/compare

    Cluster-based against peer-to-peer and distributed offline:
    camnet sim compare --scenario cube50 --approach cluster,p2p,offline --out out/cluster
    """
    approaches = _check_approaches(approach)
    ds = _load_dataset(scenario, seed, duration_s, None, None, None, None)
    radio = _radio(None, range_m, loss, None, None)
    node = _node_params(node_param, approaches)
    results = _run_many(approaches, ds, radio, node, steps, settle_s, 10.0, seed, out, progress, workers)
    typer.echo(_table(results))
    typer.echo(f"wrote {out}")


# --------------------------------------------------------------------------------------------
# Tracking with PTZ cameras: `track`.
# --------------------------------------------------------------------------------------------
@app.command("track")
def track_cmd(
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Directory for metrics.json (per image and "
                                             "summary, one entry per control).")] = None,
    control: Annotated[str, typer.Option(
        "--control", help="cooperative (biased camera ordering, papers/002), sequential (turns in id order), "
        "best (always the best-aligned camera), fixed (wide cameras, no control); comma-separate several, or "
        "all.")] = "cooperative,fixed",
    targets: Annotated[int, typer.Option("--targets", min=1, help="Walking targets.")] = 5,
    weights: Annotated[str | None, typer.Option(
        "--weights", help="Imaging weight per target, comma-separated (default 1 each), e.g. 1,1,1,1,10.")] = None,
    walk: Annotated[str, typer.Option("--walk", help="waypoints or wandering.")] = "waypoints",
    steps: Annotated[int, typer.Option("--steps", min=2, help="Images (1 per second).")] = 120,
    seed: Annotated[int, typer.Option("--seed", "-s", help="Seed of the walks, the noise and the radio.")] = 0,
    loss: Annotated[float, typer.Option("--loss", help="Consensus message loss per link, e.g. 0.2.")] = 0.0,
    size_fraction: Annotated[float, typer.Option(
        "--size-fraction", help="Detection noise as a fraction of the target's height in pixels.")] = 0.1,
    identified: Annotated[bool, typer.Option(
        "--identified", help="The targets carry markers of distinct colours: a detection shows its target.")] = False,
    room: Annotated[str, typer.Option(
        "--room", help="ucr3 (the paper's three cameras over 12 m × 12 m) or hall10 (ten cameras along the long "
        "walls of a 30 m × 12 m hall).")] = "ucr3",
    zoom_px: Annotated[str | None, typer.Option(
        "--zoom-px", help="The lens: widest and longest focal length in pixels of the 640-pixel-wide image, e.g. "
        "719,12937 for an EVI-D70's 48°-wide 18x zoom (default the room's 5-50 mm lens, 104° wide).")] = None,
    saturation_sd_m: Annotated[float | None, typer.Option(
        "--saturation-sd-m", min=0.0, help="Tracking better than this standard deviation (m) is worth little in "
        "the value, so imaging can compete with it (default 0.2, docs/tracking.md); 0 for the paper's Eq. 18 "
        "(information summed).")] = None,
    compute_time: Annotated[bool, typer.Option(
        "--compute-time", help="The nodes' compute takes simulated time (each handler's processor time advances "
        "its node's clock): an image's turns run one after another and end by its deadline, cut short where the "
        "time runs out. Measured times vary from run to run; without it a turn takes no time.")] = False,
) -> None:
    """Track walking targets with the paper's three PTZ cameras over a 12 m × 12 m floor (papers/002, Sec. VI-C):
    the tracker brains on the simulated radio, the cameras choosing their settings each image, the heads moving.

    With --out: metrics.json, and per control a top view of the fields of view, the targets and their 2σ
    ellipses at three instants (topview_<control>.png) and the heads' settings over time (settings_<control>.png);
    each target's track σ and error over time against P̄ (uncertainty.png).

    Example: camnet sim track --control all --weights 1,1,1,1,10 --steps 120 --out out/track
    """
    import json

    from camnet.errors import InputError
    from camnet.sim.track import CONTROLS, TrackOptions, run_tracking
    from camnet.tracking.value import ValueParams

    controls = list(CONTROLS) if control == "all" else [c.strip() for c in control.split(",") if c.strip()]
    try:
        w = tuple(float(x) for x in weights.split(",")) if weights else ()
    except ValueError as e:
        raise InputError(f"weights must be numbers, comma-separated: {weights!r}", where="--weights") from e
    extra = {}
    if zoom_px:
        try:
            extra["zoom_px"] = tuple(float(x) for x in zoom_px.split(","))
        except ValueError as e:
            raise InputError(f"--zoom-px must be two numbers, comma-separated: {zoom_px!r}", where="--zoom-px") from e
        if len(extra["zoom_px"]) != 2:
            raise InputError(f"--zoom-px must be two numbers, widest first: {zoom_px!r}", where="--zoom-px")
    runs = {}
    for c in controls:
        r = run_tracking(TrackOptions(control=c, targets=targets, weights=w, walk=walk, steps=steps, seed=seed,
                                      loss=loss, size_fraction=size_fraction, identified=identified, room=room,
                                      compute_time=compute_time, value=ValueParams() if saturation_sd_m is None
                                      else ValueParams(saturation_sd_m=saturation_sd_m), **extra))
        runs[c] = r
        s = r.summary
        typer.echo(f"{c:12s} RMSE {s['rmse_m']:.3f} m, every target tracked {s['all_tracked_fraction']:.0%} of "
                   f"the images (worst target {s['worst_target_tracked_fraction']:.0%}), imaging utility "
                   f"{s['imaging_utility_mean']:.2f}, high-weight target {s['pixels_on_high_weight_median']:.0f} px "
                   f"tall (median), {s['bits_per_target_per_image']:.0f} bits per target per image per node, "
                   f"{s['turns_per_image']:.1f} turns per image ({s['turn_bits_per_node_per_image']:.0f} bits per "
                   f"node), busiest node's compute {s['compute_s_median'] * 1e3:.0f} ms per image (median)"
                   + ("" if s["turns_end_s_max"] is None else
                      f", last turn ended {s['turns_end_s_max'] * 1e3:.0f} ms after the image at most "
                      f"({s['counters'].get('turns_cut_at_deadline', 0)} turns cut at the deadline)"))
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        from camnet.sim.track_plots import write_track_figures

        (out / "metrics.json").write_text(json.dumps({c: {"summary": r.summary, "rows": r.rows}
                                                      for c, r in runs.items()}, indent=1))
        figures = write_track_figures(runs, out)
        typer.echo(f"wrote {out / 'metrics.json'} and {len(figures)} figures")
