"""Figures of the tracking runs (papers/002's Figs. 3-4 and more): top views of the cameras' fields of view on the
floor with the targets and their tracks' uncertainty ellipses, every target's track σ and error over time against
P̄, and every camera's settings over time. matplotlib with the Agg backend (camnet.sim.plots._plt)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from camnet.sim.plots import _plt
from camnet.tracking.views import PtzSetting, TargetCamera
from camnet.world.rooms import PIXEL_PITCH_MM

ELLIPSE_SIGMAS = 2.0  # the ellipses are 2σ: the target is inside with probability 0.86
CAMERA_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
                  "tab:olive", "tab:cyan", "tab:grey")


def ellipse_xy(cov_m2: np.ndarray, centre_m: np.ndarray, sigmas: float = ELLIPSE_SIGMAS, n: int = 48
               ) -> np.ndarray:
    """The ``sigmas``-σ ellipse of a 2×2 position covariance around ``centre_m``: points (n + 1, 2), closed."""
    vals, vecs = np.linalg.eigh(np.asarray(cov_m2, float))
    a = np.linspace(0.0, 2.0 * math.pi, n + 1)
    circle = np.column_stack([np.cos(a), np.sin(a)]) * (sigmas * np.sqrt(np.maximum(vals, 0.0)))
    return np.asarray(centre_m, float) + circle @ vecs.T


def top_view(ax, cameras: list[TargetCamera], settings: list[PtzSetting], floor_m, truth_m: np.ndarray,
             tracks: list[tuple[np.ndarray, np.ndarray] | None], weights: np.ndarray | None = None,
             paths_m: np.ndarray | None = None, title: str = "") -> None:
    """One top view: the floor, each camera with its field of view where it meets the floor, every target (the
    high-weight ones as stars) with its recent path, and each target's track as its 2σ ellipse (``tracks`` per
    target: (mean (2,), covariance (2, 2)) or None without a track)."""
    (x0, x1), (y0, y1) = floor_m
    ax.add_patch(_plt().Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=1.0, color="black"))
    for i, (cam, s) in enumerate(zip(cameras, settings, strict=True)):
        colour = CAMERA_COLOURS[i % len(CAMERA_COLOURS)]
        poly = cam.floor_footprint(s)
        ax.fill(poly[:, 0], poly[:, 1], color=colour, alpha=0.15, lw=0)
        ax.plot(poly[:, 0], poly[:, 1], color=colour, lw=0.8)
        c = cam.model.T_world_base[:3, 3]
        label = f"C{i + 1} {cam.model.focal_px(s.zoom) * PIXEL_PITCH_MM:.0f} mm"
        ax.plot(c[0], c[1], marker="^", ms=9, color=colour, mec="black")
        ax.annotate(label, (c[0], c[1]), xytext=(4, 4), textcoords="offset points", fontsize=7, color=colour)
    w = np.ones(len(truth_m)) if weights is None or not len(weights) else np.asarray(weights, float)
    high = w >= w.max() if w.max() > w.min() else np.zeros(len(w), bool)
    for j, p in enumerate(truth_m):
        if paths_m is not None:
            ax.plot(paths_m[:, j, 0], paths_m[:, j, 1], color="grey", lw=0.6, alpha=0.7)
        ax.plot(p[0], p[1], marker="*" if high[j] else "o", ms=10 if high[j] else 5, color="black")
        ax.annotate(f"T{j + 1}", (p[0], p[1]), xytext=(3, -9), textcoords="offset points", fontsize=7)
        if tracks[j] is not None:
            mean, cov = tracks[j]
            e = ellipse_xy(cov, mean)
            ax.plot(e[:, 0], e[:, 1], color="crimson", lw=0.9)
    ax.set_xlim(x0 - 1.0, x1 + 1.0)
    ax.set_ylim(y0 - 1.0, y1 + 1.0)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=8)


def _tracks_of(row: dict) -> list[tuple[np.ndarray, np.ndarray] | None]:
    return [None if m is None else (np.asarray(m), np.array([[c[0], c[1]], [c[1], c[2]]]))
            for m, c in zip(row["track_m"], row["cov_m2"], strict=True)]


def write_track_figures(runs: dict, out_dir: str | Path, P_bar_m: float = 1.0, trail: int = 10) -> list[Path]:
    """Per control (``runs``: control → camnet.sim.track.TrackRun): ``topview_<control>.png`` (three instants of
    the run), ``settings_<control>.png`` (pan, tilt and focal length per camera over time); for all controls
    ``uncertainty.png`` (each target's track σ and error over time against P̄). Returns the paths written."""
    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for control, run in runs.items():
        rows = run.rows
        truth = np.array([r["truth_m"] for r in rows])  # (images, targets, 2)
        picks = sorted({min(len(rows) - 1, k) for k in (len(rows) // 4, len(rows) // 2, len(rows) - 1)})
        fig, axes = plt.subplots(1, len(picks), figsize=(4.2 * len(picks), 4.4), squeeze=False)
        for ax, k in zip(axes[0], picks, strict=True):
            settings = [PtzSetting(*s) for s in rows[k]["settings"]]
            n_ok = int(np.sum(rows[k]["tracked"]))
            top_view(ax, run.cameras, settings, run.floor_m, truth[k], _tracks_of(rows[k]), run.weights,
                     truth[max(0, k - trail):k + 1], f"{control}, image {k}: {n_ok}/{truth.shape[1]} tracked")
        fig.tight_layout()
        paths.append(_save(plt, fig, out / f"topview_{control}.png"))
        t = [r["t_s"] for r in rows]
        S = np.array([r["settings"] for r in rows])  # (images, cameras, 3)
        fig, axes = plt.subplots(3, 1, figsize=(6.4, 6.0), sharex=True)
        for i in range(S.shape[1]):
            colour = CAMERA_COLOURS[i % len(CAMERA_COLOURS)]
            axes[0].plot(t, np.degrees(S[:, i, 0]), color=colour, lw=0.9, label=f"C{i + 1}")
            axes[1].plot(t, np.degrees(S[:, i, 1]), color=colour, lw=0.9)
            axes[2].plot(t, S[:, i, 2], color=colour, lw=0.9)
        for ax, label in zip(axes, ("pan (°)", "tilt (°)", "zoom (focal px)"), strict=True):
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        axes[2].set_yscale("log")
        axes[2].set_xlabel("time (s)")
        axes[0].legend(fontsize=7, ncol=min(5, S.shape[1]))
        axes[0].set_title(f"the heads' reached settings — {control}", fontsize=9)
        fig.tight_layout()
        paths.append(_save(plt, fig, out / f"settings_{control}.png"))
    fig, axes = plt.subplots(len(runs), 2, figsize=(10.0, 2.2 * len(runs) + 0.6), sharex=True, squeeze=False)
    for (ax_sd, ax_err), (control, run) in zip(axes, runs.items(), strict=True):
        t = [r["t_s"] for r in run.rows]
        for ax, key, label in ((ax_sd, "sd_m", "track σ (m)"), (ax_err, "error_m", "track error (m)")):
            v = np.array([[np.nan if x is None else x for x in r[key]] for r in run.rows])
            for j in range(v.shape[1]):
                ax.plot(t, v[:, j], lw=0.8, label=f"T{j + 1}")
            ax.axhline(P_bar_m, color="black", ls="--", lw=0.8, label="P̄")
            ax.set_yscale("log")
            ax.set_ylabel(label)
            ax.set_title(control, fontsize=8)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=6)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.tight_layout()
    paths.append(_save(plt, fig, out / "uncertainty.png"))
    return paths


def _save(plt, fig, path: Path) -> Path:
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
