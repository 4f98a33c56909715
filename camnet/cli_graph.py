"""`camnet graph ...`: the vision graph from feature digests (docs/vision_graph.md).

`camnet graph digest IMAGE` writes one camera's digest; `camnet graph build IMAGES...` finds the vision graph of many
images (every image's digest matched against every other image), draws it and, given a simulated scene's ground
truth, scores it (P_d, P_fa, the ROC); `camnet graph status` shows a network of vision-graph daemons. Each command
calls its own run_* function (status: camnet.status.render_graph_table).
"""

from __future__ import annotations

from pathlib import Path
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

NAME = "graph"
app = typer.Typer(
    help="The vision graph: which cameras see the same scene, found by exchanging compact feature digests "
    "(SIFT features chosen strong and spread, PCA-compressed; paper 001 §III). See docs/vision_graph.md.",
    no_args_is_help=True,
)

# The defaults of camnet.vision.digest.DigestOptions, repeated so `--help` needs no NumPy (a test keeps them equal)
DEFAULT_FEATURES = 411
DEFAULT_DIMS = 16
DEFAULT_CELLS = 16
DEFAULT_THRESHOLD = 20
DEFAULT_RULE = "min"


def run_digest(image: Path, output: Path | None, *, n_features: int = DEFAULT_FEATURES, n_dims: int = DEFAULT_DIMS,
               n_cells: int = DEFAULT_CELLS, sender: int = 0, max_detected: int = 0) -> str:
    """Read IMAGE (any format OpenCV reads, as grey), write its digest's wire bytes to OUTPUT (default: IMAGE with
    the suffix .digest) and say what was written."""
    import time

    import cv2

    from camnet import wire
    from camnet.errors import InputError
    from camnet.vision.digest import DigestOptions, build_digest, extract_features

    for flag, value, lo, hi in (("--features", n_features, 1, 0xFFFF), ("--dims", n_dims, 1, 128),
                                ("--cells", n_cells, 1, n_features), ("--sender", sender, 0, 0xFFFF)):
        if not lo <= value <= hi:
            raise InputError(f"{flag} must be in {lo}..{hi}, found {value}")
    options = DigestOptions(n_features=n_features, n_dims=n_dims, n_cells=n_cells, max_detected=max_detected)
    if not image.is_file():
        raise InputError(f"image {image} does not exist" if not image.exists() else f"{image} is not a file")
    grey = cv2.imread(str(image), cv2.IMREAD_GRAYSCALE)
    if grey is None:
        raise InputError(f"cannot read {image} as an image (OpenCV reads PNG, JPEG, TIFF, BMP, PGM, ...)")
    t0 = time.perf_counter()
    features = extract_features(grey, max_detected=options.max_detected, strength=options.strength)
    digest = build_digest(features, options, sender=sender)
    elapsed_s = time.perf_counter() - t0
    data = wire.encode(digest)
    output = output if output is not None else image.with_suffix(".digest")
    try:
        output.write_bytes(data)
    except OSError as e:
        raise InputError(f"cannot write {output}: {e.strerror or e}") from None
    h, w = grey.shape
    short = "" if digest.n_features == min(n_features, len(features)) else " (fewer distinct positions)"
    return (f"wrote {output}: {len(data)} bytes ({8 * len(data)} bits), {digest.n_features} of {len(features)} "
            f"SIFT features kept{short} (M={n_features}, K={n_dims}, c={n_cells}), {w}x{h} px image, "
            f"{1e3 * elapsed_s:.0f} ms")


@app.command("digest")
def digest_cmd(
    image: Path = typer.Argument(..., help="The camera's image (PNG, JPEG, ...; read as grey)."),
    output: Path = typer.Option(None, "--output", "-o", help="Digest file to write: the wire message's bytes "
                                "(default: IMAGE with the suffix .digest)."),
    features: int = typer.Option(DEFAULT_FEATURES, "--features", help="M: features in the digest (the k-d tree "
                                 "keeps the strongest M/c of each cell)."),
    dims: int = typer.Option(DEFAULT_DIMS, "--dims", help="K: principal components per descriptor (1-128)."),
    cells: int = typer.Option(DEFAULT_CELLS, "--cells", help="c: k-d tree cells that spread the features over "
                              "the image."),
    sender: int = typer.Option(0, "--sender", help="Node id written in the digest (u16)."),
    max_detected: int = typer.Option(0, "--max-detected", help="Keep at most this many SIFT features (0: all)."),
) -> None:
    """Write IMAGE's feature digest and print its size in bytes and the features it keeps.

    The digest's length is fixed by M and K: L = 143 + 132 K + M (K + 4) bytes (docs/vision_graph.md has the byte
    layout). Example: camnet graph digest cam3.png -o cam3.digest --features 128 --dims 16
    """
    typer.echo(run_digest(image, output, n_features=features, n_dims=dims, n_cells=cells, sender=sender,
                          max_detected=max_detected))


# ---- camnet graph build -------------------------------------------------------------------------------------------
GRAPH_FORMAT = "camnet.vision_graph/1"


def _read_images(images: list[Path]):
    """Every image as grey, or one error naming each missing or unreadable file."""
    import cv2

    from camnet.errors import InputError

    grey, bad = [], []
    for p in images:
        if not p.exists():
            bad.append(f"{p} (does not exist)")
            continue
        if not p.is_file():
            bad.append(f"{p} (not a file)")
            continue
        g = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if g is None:
            bad.append(f"{p} (not an image OpenCV reads: PNG, JPEG, TIFF, BMP, PGM, ...)")
            continue
        grey.append(g)
    if bad:
        raise InputError(f"cannot read {len(bad)} of {len(images)} images: {'; '.join(bad)}")
    return grey


def _node_names(images: list[Path]) -> list[str]:
    """The image file names, or the paths as given where two files share a name."""
    names = [p.name for p in images]
    return names if len(set(names)) == len(names) else [str(p) for p in images]


def _read_truth(path: Path, images: list[Path]):
    """From a `camnet sim scene` ground_truth.json: each image's camera id, centre (m, world) and optical axis (world),
    and the true edges among the given images as index pairs (i < j)."""
    import json

    import numpy as np

    from camnet.calib.formats import GROUND_TRUTH_FORMAT
    from camnet.errors import InputError

    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError("ground truth file does not exist", where=str(path)) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"cannot read the ground truth as JSON: {e}", where=str(path)) from None
    if not isinstance(data, dict) or data.get("format") != GROUND_TRUTH_FORMAT:
        raise InputError(f"expected a {GROUND_TRUTH_FORMAT} file (written by camnet sim scene)", where=str(path))
    cams = data.get("cameras")
    graph = data.get("vision_graph")
    if not isinstance(cams, dict) or not isinstance(graph, dict) or not isinstance(graph.get("edges"), list):
        raise InputError("expected 'cameras' and 'vision_graph.edges' (a textured scene's truth, camnet sim scene)",
                         where=str(path))
    by_image = {}
    for cid, c in cams.items():
        if isinstance(c, dict) and "image" in c:
            R = np.asarray(c.get("R_world_camera", np.full((3, 3), np.nan)), float).reshape(3, 3)
            by_image[str(c["image"])] = (str(cid), np.asarray(c.get("t_world_camera", [np.nan] * 3), float),
                                         R[:, 2])  # the camera's z axis (forward) in the world
    ids, centres, axes, missing = [], [], [], []
    for p in images:
        if p.name not in by_image:
            missing.append(p.name)
            continue
        ids.append(by_image[p.name][0])
        centres.append(by_image[p.name][1])
        axes.append(by_image[p.name][2])
    if missing:
        raise InputError(f"{len(missing)} images are not cameras of the ground truth (matched by file name): "
                         f"{', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}", where=str(path))
    if len(set(ids)) != len(ids):
        raise InputError("two of the images are the same camera of the ground truth (matched by file name)",
                         where=str(path))
    index = {cid: k for k, cid in enumerate(ids)}
    edges = set()
    for e in graph["edges"]:
        if not (isinstance(e, list) and len(e) == 2):
            raise InputError(f"vision_graph.edges must hold camera-id pairs, found {e!r}", where=str(path))
        a, b = (index.get(str(x)) for x in e)
        if a is not None and b is not None and a != b:
            edges.add((min(a, b), max(a, b)))
    return ids, np.array(centres).reshape(-1, 3), edges, np.array(axes).reshape(-1, 3)


def _plot_graph(path: Path, names: list[str], xy, heading, S, edge, truth_edges, title: str) -> None:
    """The vision graph: nodes at `xy` (metres, a top view; `heading` the optical axes' x, y) or on a circle, found
    edges drawn, and with the truth, found and true (green), found but false (red), true but missed (grey, dashed).
    Saved with a 128-colour palette (PIL, which matplotlib needs anyway): a third of the size of full RGB."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    n = len(names)
    if xy is None:
        a = 2 * np.pi * np.arange(n) / max(n, 1)
        xy = np.column_stack([np.cos(a), np.sin(a)])
    fig, ax = plt.subplots(figsize=(6.4, 5.6), dpi=100)
    for i in range(n):
        for j in range(i + 1, n):
            found, true = bool(edge[i, j]), truth_edges is not None and (i, j) in truth_edges
            if not (found or true):
                continue
            if truth_edges is None:
                style = {"color": "C0", "lw": 0.6 + 2.0 * min(1.0, min(S[i, j], S[j, i]) / 100)}
            elif found and true:
                style = {"color": "tab:green", "lw": 1.0}
            elif found:
                style = {"color": "tab:red", "lw": 1.3}
            else:
                style = {"color": "0.6", "lw": 0.8, "ls": "--"}
            ax.plot(xy[[i, j], 0], xy[[i, j], 1], zorder=1, **style)
    if heading is not None:
        span = float(np.ptp(xy, axis=0).max()) or 1.0
        h = heading / np.maximum(np.linalg.norm(heading, axis=1, keepdims=True), 1e-12)
        ax.quiver(xy[:, 0], xy[:, 1], h[:, 0], h[:, 1], angles="xy", scale_units="xy", scale=1 / (0.05 * span),
                  width=0.004, color="0.3", zorder=2)
    ax.scatter(xy[:, 0], xy[:, 1], s=60, color="white", edgecolor="black", zorder=2)
    short = [nm.rsplit(".", 1)[0].removeprefix("view_") for nm in names]
    for k in range(n):
        ax.annotate(short[k], xy[k], fontsize=7, ha="center", va="center", zorder=3)
    if truth_edges is not None:
        for col, ls, lab in (("tab:green", "-", "found, true"), ("tab:red", "-", "found, not true"),
                             ("0.6", "--", "true, missed")):
            ax.plot([], [], color=col, ls=ls, label=lab)
        ax.legend(fontsize=7, loc="best")
        ax.set_xlabel("x (m, world)")
        ax.set_ylabel("y (m, world)")
        ax.set_aspect("equal", adjustable="datalim")
    else:
        ax.set_axis_off()
        ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    import io

    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    buf.seek(0)
    try:
        Image.open(buf).convert("RGB").quantize(colors=128).save(path, optimize=True)
    except OSError as e:
        from camnet.errors import InputError

        raise InputError(f"cannot write {path}: {e.strerror or e}") from None


def _plot_roc(path: Path, score, is_edge, tau: int, rule: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from camnet.vision.matching import roc_curve

    _, p_d, p_fa = roc_curve(score, is_edge)
    fig, ax = plt.subplots(figsize=(5.0, 4.2), dpi=100)
    ax.plot(np.r_[1.0, p_fa], np.r_[1.0, p_d], "-", color="C0", lw=1.5, label=f"τ varied, rule {rule}")
    on = np.asarray(score) >= tau
    y = np.asarray(is_edge, bool)
    ax.plot(on[~y].mean() if (~y).any() else np.nan, on[y].mean() if y.any() else np.nan, "o", color="black",
            mfc="none", ms=8, mew=1.6, label=f"τ = {tau}")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("P_fa (non-edges found)")
    ax.set_ylabel("P_d (true edges found)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=100)
    except OSError as e:
        from camnet.errors import InputError

        raise InputError(f"cannot write {path}: {e.strerror or e}") from None
    finally:
        plt.close(fig)


def run_build(images: list[Path], output: Path | None = None, *, png: Path | None = None, truth: Path | None = None,
              roc: Path | None = None, n_features: int = DEFAULT_FEATURES, n_dims: int = DEFAULT_DIMS,
              n_cells: int = DEFAULT_CELLS, threshold: int = DEFAULT_THRESHOLD, rule: str = DEFAULT_RULE,
              max_detected: int = 0, progress=None) -> str:
    """The vision graph of IMAGES: each image's digest, every ordered pair matched (i's digest against j's full
    SIFT list), the undirected edge from the two directed scores. Writes OUTPUT (JSON), PNG (the graph) and, with
    TRUTH (a camnet sim scene ground_truth.json), ROC; returns the summary. `progress(str)` hears each step."""
    import time

    import numpy as np

    from camnet import wire
    from camnet.calib.formats import atomic_write_json
    from camnet.errors import InputError
    from camnet.vision.digest import DigestOptions, build_digest, digest_length_bytes, extract_features
    from camnet.vision.matching import match_digest, pair_score

    say = progress or (lambda _msg: None)
    for flag, value, lo, hi in (("--features", n_features, 1, 0xFFFF), ("--dims", n_dims, 1, 128),
                                ("--cells", n_cells, 1, n_features), ("--threshold", threshold, 1, 1 << 30)):
        if not lo <= value <= hi:
            raise InputError(f"{flag} must be in {lo}..{hi}, found {value}")
    if rule not in ("min", "max"):
        raise InputError(f"--rule must be 'min' (both directions reach τ) or 'max' (either does), found {rule!r}")
    if len(images) < 2:
        raise InputError(f"a vision graph needs at least 2 images, found {len(images)}")
    if roc is not None and truth is None:
        raise InputError("--roc needs --truth (the true edges to score against)")
    options = DigestOptions(n_features=n_features, n_dims=n_dims, n_cells=n_cells, edge_threshold=threshold,
                            edge_rule=rule, max_detected=max_detected)
    truth_data = _read_truth(truth, images) if truth is not None else None
    for out in (png, roc):
        if out is not None:
            out.parent.mkdir(parents=True, exist_ok=True)
    grey = _read_images(images)
    names = _node_names(images)
    n = len(images)

    t0 = time.perf_counter()
    features, digests, sizes = [], [], []
    for i, g in enumerate(grey):
        f = extract_features(g, max_detected=options.max_detected, strength=options.strength)
        data = wire.encode(build_digest(f, options, sender=i))
        features.append(f)
        digests.append(wire.decode(data))  # what the other cameras receive
        sizes.append(len(data))
        say(f"digest {i + 1}/{n} {names[i]}: {len(f)} SIFT features, {digests[-1].n_features} in the digest, "
            f"{len(data)} bytes")
    t_digest = time.perf_counter() - t0

    S = np.zeros((n, n), dtype=int)
    total, done, t1 = n * (n - 1), 0, time.perf_counter()
    for i in range(n):
        for j in range(n):
            if i != j:
                S[i, j] = match_digest(digests[i], features[j], options).score
                done += 1
        el = time.perf_counter() - t1
        say(f"matched {done}/{total} ordered pairs ({names[i]}'s digest in every other image), {el:.1f} s, "
            f"~{el / done * (total - done):.0f} s left")
    t_match = time.perf_counter() - t1

    pair = pair_score(S, S.T, rule)
    edge = (pair >= threshold) & ~np.eye(n, dtype=bool)
    iu, ju = np.triu_indices(n, 1)
    truth_edges = truth_data[2] if truth_data is not None else None
    doc = {
        "format": GRAPH_FORMAT,
        "options": {"n_features": n_features, "n_dims": n_dims, "n_cells": n_cells, "edge_threshold": threshold,
                    "edge_rule": rule, "max_detected": max_detected, "ratio": options.ratio,
                    "grow_ratio": options.grow_ratio, "ransac_px": options.ransac_px,
                    "epipolar_px": options.epipolar_px},
        "digest_length_bytes": digest_length_bytes(n_features, n_dims),
        "nodes": [{"name": names[k], "image": str(images[k]), "sift_features": len(features[k]),
                   "digest_features": digests[k].n_features, "digest_bytes": sizes[k]}
                  | ({"camera_id": truth_data[0][k]} if truth_data else {}) for k in range(n)],
        "edges": [{"a": names[i], "b": names[j], "score_ab": int(S[i, j]), "score_ba": int(S[j, i]),
                   "score": int(pair[i, j]), "edge": bool(edge[i, j])}
                  | ({"true_edge": (int(i), int(j)) in truth_edges} if truth_edges is not None else {})
                  for i, j in zip(iu, ju, strict=True)],
        "decision": "edge when score >= edge_threshold; score = min(score_ab, score_ba) for edge_rule 'min' (both "
                "directions), max for 'max' (either); score_ab = correspondences of a's digest in b's features",
    }
    lines = [f"{n} images, digest {doc['digest_length_bytes']} bytes ({8 * doc['digest_length_bytes']} bits) each "
             f"(M={n_features}, K={n_dims}, c={n_cells}); {int(edge[iu, ju].sum())} edges of {len(iu)} pairs at "
             f"τ={threshold}, rule {rule}; digests {t_digest:.1f} s ({1e3 * t_digest / n:.0f} ms an image), "
             f"{total} matches {t_match:.1f} s ({1e3 * t_match / total:.1f} ms a pair)"]
    if truth_edges is not None:
        y = np.array([(int(i), int(j)) in truth_edges for i, j in zip(iu, ju, strict=True)])
        found = edge[iu, ju]
        p_d = float(found[y].mean()) if y.any() else float("nan")
        p_fa = float(found[~y].mean()) if (~y).any() else float("nan")
        doc["truth"] = {"file": str(truth), "true_edges": int(y.sum()), "found_true": int((found & y).sum()),
                        "found_false": int((found & ~y).sum()), "missed": int((~found & y).sum()), "p_d": p_d,
                        "p_fa": p_fa}
        lines.append(f"against {truth}: P_d = {p_d:.3f} ({int((found & y).sum())} of {int(y.sum())} true edges), "
                     f"P_fa = {p_fa:.3f} ({int((found & ~y).sum())} of {int((~y).sum())} non-edges)")
    if output is not None:
        try:
            atomic_write_json(output, doc)
        except OSError as e:
            raise InputError(f"cannot write {output}: {e.strerror or e}") from None
        lines.append(f"wrote {output}")
    if png is not None:
        xy = truth_data[1][:, :2] if truth_data is not None and np.isfinite(truth_data[1]).all() else None
        heading = truth_data[3][:, :2] if xy is not None and np.isfinite(truth_data[3]).all() else None
        _plot_graph(png, names, xy, heading, S, edge, truth_edges,
                    f"vision graph: {n} images, {int(edge[iu, ju].sum())} edges (τ = {threshold}, rule {rule})"
                    + (" — cameras at their true positions" if xy is not None else ""))
        lines.append(f"wrote {png}")
    if roc is not None:
        y = np.array([(int(i), int(j)) in truth_edges for i, j in zip(iu, ju, strict=True)])
        _plot_roc(roc, pair[iu, ju], y, threshold, rule, f"ROC of {n} images, M={n_features}, K={n_dims}")
        lines.append(f"wrote {roc}")
    return "\n".join(lines)


@app.command("build")
def build_cmd(
    images: list[Path] = typer.Argument(..., help="The cameras' images (PNG, JPEG, ...; read as grey), one a "
                                        "camera; at least 2."),
    output: Path = typer.Option(None, "--output", "-o", help="Write the graph as JSON (camnet.vision_graph/1): "
                                "nodes (image names) and every pair with both directed scores and the decision."),
    png: Path = typer.Option(None, "--png", help="Draw the graph to this PNG (with --truth: nodes at the true camera "
                             "positions, found/false/missed edges coloured; else on a circle)."),
    truth: Path = typer.Option(None, "--truth", help="A ground_truth.json from `camnet sim scene`: print P_d and "
                               "P_fa against its true edges (images matched by file name)."),
    roc: Path = typer.Option(None, "--roc", help="With --truth: the ROC (P_d against P_fa as τ varies) to this PNG."),
    features: int = typer.Option(DEFAULT_FEATURES, "--features", help="M: features in each digest."),
    dims: int = typer.Option(DEFAULT_DIMS, "--dims", help="K: principal components per descriptor (1-128)."),
    cells: int = typer.Option(DEFAULT_CELLS, "--cells", help="c: k-d tree cells spreading the features."),
    threshold: int = typer.Option(DEFAULT_THRESHOLD, "--threshold", help="τ: an edge when the pair's score (epipolar-"
                                  "consistent correspondences) reaches this."),
    rule: str = typer.Option(DEFAULT_RULE, "--rule", help="The pair's score from its two directed scores: 'min' "
                             "(both directions must reach τ) or 'max' (either)."),
    max_detected: int = typer.Option(0, "--max-detected", help="Keep at most this many SIFT features (0: all)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress on stderr."),
) -> None:
    """Find which cameras see the same scene: the vision graph of IMAGES from feature digests (paper 001 §III).

    Each image's SIFT features are compressed into a digest (what a camera
    would send its neighbours). Every digest is matched against every other
    image's full feature list (N images: N(N-1) matches, progress on stderr),
    each match scored by its correspondences consistent with a robust
    fundamental matrix; a pair is an edge when its score, the min (or max) of
    its two directed scores, reaches τ. The defaults are the operating point
    of the ROC study in docs/vision_graph.md (P_d 0.80 at P_fa 0.03 on
    held-out textured scenes, 10 475-byte digests).

    Example, on a simulated scene with its truth:

    camnet sim scene courtyard --views 20 --seed 1 --out scene

    camnet graph build scene/view_*.png -o graph.json --png graph.png
    --truth scene/ground_truth.json --roc roc.png
    """
    progress = None if quiet else (lambda msg: typer.echo(msg, err=True))
    typer.echo(run_build(images, output, png=png, truth=truth, roc=roc, n_features=features, n_dims=dims,
                         n_cells=cells, threshold=threshold, rule=rule, max_detected=max_detected, progress=progress))


@app.command("status")
def status_cmd(
    network: NetworkOption = "camnet",
    connect: ConnectOption = [],  # noqa: B006 - typer copies the default
    zenoh_config: ZenohConfigOption = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print every vision-graph node's status as one JSON "
                                          "document.")] = False,
    watch: WatchOption = False,
    interval_s: IntervalOption = 1.0,
    timeout_s: TimeoutOption = 2.0,
) -> None:
    """Every vision-graph camera of a network (node.brains = ["graph"]): its round's phase, the image's instant,
    the edges it decided and its vision neighbours, its cluster (or why it has none), the cluster solve's mean
    reprojection, whether its estimate was refined by belief propagation, and the messages that came too late
    for their phase (docs/vision_graph.md, "The daemon"). --json gives every figure, the estimates included.

    Example: camnet graph status --network lab --connect tcp/192.0.2.10:7447 --watch
    """
    from camnet.cli_daemon import status_view
    from camnet.status import render_graph_table

    def graph_only(snap: dict) -> dict:
        return {**snap, "nodes": {n: s for n, s in snap["nodes"].items() if s.get("graph")}}

    status_view(network, connect, zenoh_config, as_json, watch, interval_s, timeout_s, graph_only,
                render_graph_table)
