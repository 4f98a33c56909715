"""`camnet calibrate plot`: one picture of a calibration for reports and issues, from files alone.

Left, the cameras in the world frame (the reference camera's): a frustum per camera, its id, its 2σ position
ellipsoid (magnified by a stated factor: millimetres do not show at room scale), coloured by the 1σ position
error; with observations, the wand's fitted LED positions (the volume it covered). Right, per camera: the
reprojection residuals (RMS per coordinate, and with observations the median residual length) and the 1σ
position and rotation errors. matplotlib with the Agg backend (camnet.sim.plots._plt).
"""

from __future__ import annotations

import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from camnet.calib.formats import Calibration, sorted_ids
from camnet.errors import InputError
from camnet.geometry.camera import PinholeCamera

ELLIPSOID_SIGMAS = 2.0  # a 3-D position lies inside its 2σ ellipsoid with probability 0.74
FIGURE_SIZE_IN = (13.0, 7.0)  # 1300 × 700 px at the default 100 dpi
MAX_WAND_POINTS = 4000  # LED positions drawn (evenly subsampled): enough to show coverage, small PNGs
FORMATS = ("png", "pdf", "svg")


@dataclass
class PlotFigures:
    """What the picture shows, in numbers (the command prints a line of it; tests compare it with the solve)."""

    path: Path
    size_px: tuple[int, int]
    cameras: list[str]
    residual_source: str  # "observations", "calibration" (reprojection_rms_px in the file) or "none"
    rms_px: dict[str, float] = field(default_factory=dict)  # per camera, per coordinate
    median_px: dict[str, float] = field(default_factory=dict)  # per camera, residual length (observations only)
    sigma_position_m: dict[str, float] = field(default_factory=dict)  # √trace of the position block, 1σ
    sigma_rotation_deg: dict[str, float] = field(default_factory=dict)
    ellipsoid_scale: float = 1.0
    wand_points: int = 0  # LED positions drawn


def plot_calibration(calibration: Calibration, output: str | Path, *,
                     intrinsics: dict[str, PinholeCamera] | None = None, fit=None, title: str | None = None,
                     source: str | None = None, dpi: int = 100) -> PlotFigures:
    """Draw `calibration` into `output` (.png, .pdf or .svg). `intrinsics` shape the frusta (else 60° square
    ones); `fit` (camnet.calib.solve.WandFit) adds the wand's points and the residuals measured on the
    observations, else the residuals are the file's `reprojection_rms_px`. `source` names the calibration in
    the heading (default: the picture's name)."""
    output = Path(output)
    fmt = output.suffix.lower().lstrip(".")
    if fmt not in FORMATS:
        raise InputError(f"the picture's format comes from its name: expected .{', .'.join(FORMATS)}, found "
                         f"{output.suffix or 'no suffix'!r}", where=str(output))
    ids = sorted_ids(calibration.cameras)
    if not ids:
        raise InputError("the calibration has no calibrated camera to draw", where=source or "calibration")
    figs = _figures(calibration, ids, fit, output)
    figs.size_px = (round(FIGURE_SIZE_IN[0] * dpi), round(FIGURE_SIZE_IN[1] * dpi))

    from camnet.sim.plots import _plt

    plt = _plt()
    fig = plt.figure(figsize=FIGURE_SIZE_IN, dpi=dpi)
    # fixed places (fractions of the figure): the 3-D view large on the left, the two bar charts on the right
    ax3 = fig.add_axes((0.0, 0.1, 0.55, 0.8), projection="3d")
    _draw_layout(fig, ax3, calibration, ids, intrinsics, fit, figs)
    _draw_residuals(fig.add_axes((0.625, 0.57, 0.33, 0.3)), calibration, ids, figs)
    _draw_sigmas(fig.add_axes((0.625, 0.2, 0.33, 0.26)), ids, figs)
    s = calibration.summary or {}
    name = source or output.stem
    n_unc = len(calibration.uncalibrated or {})
    head = title or (f"{name}: {len(ids)} camera(s) in the frame of camera {calibration.reference_camera}"
                     + (f", {n_unc} uncalibrated" if n_unc else ""))
    sub = [f"wand {calibration.wand_length_m:g} m"]
    if "wand_score_pct" in s:
        sub.append(f"wand score {s['wand_score_pct']:.3f} %")
    if "sigma_px" in s:
        sub.append(f"σ̂ {s['sigma_px']:.3f} px")
    if "frames_used" in s:
        sub.append(f"{s['frames_used']} frames")
    if "outliers_rejected" in s:
        sub.append(f"{s['outliers_rejected']} outliers rejected")
    fig.suptitle(head, fontsize=11, x=0.01, ha="left")
    fig.text(0.01, 0.935, "; ".join(sub), fontsize=8.5, ha="left")
    unc = calibration.uncalibrated or {}
    if unc:
        lines = [f"uncalibrated {cid}: {unc[cid]}" for cid in sorted_ids(unc)]
        more = f" (+{len(lines) - 3} more)" if len(lines) > 3 else ""
        fig.text(0.6, 0.01, "\n".join(_clip(x, 88) for x in lines[:3]) + more, fontsize=7.5, ha="left",
                 va="bottom", color="firebrick")
    output.parent.mkdir(parents=True, exist_ok=True)
    _save(fig, output, fmt, dpi)
    plt.close(fig)
    return figs


def _save(fig, output: Path, fmt: str, dpi: int) -> None:
    """Atomic (a temporary file in the same folder, renamed); a PNG without its alpha channel, which the white
    figure does not use: 10 % smaller."""
    tmp = output.with_name(f".{output.name}.{os.getpid()}.tmp")
    try:
        if fmt == "png":
            from PIL import Image

            buf = io.BytesIO()
            fig.savefig(buf, dpi=dpi, format="png")
            buf.seek(0)
            Image.open(buf).convert("RGB").save(tmp, format="PNG", optimize=True)
        else:
            fig.savefig(tmp, dpi=dpi, format=fmt)
        os.replace(tmp, output)
    finally:
        tmp.unlink(missing_ok=True)


# ------------------------------------------------------------------------------------------------
def _figures(calibration: Calibration, ids: list[str], fit, output: Path) -> PlotFigures:
    figs = PlotFigures(output, (0, 0), ids, "none")
    for cid in ids:
        pose = calibration.cameras[cid]
        ex = pose.extra or {}
        if pose.covariance is not None:
            cov = np.asarray(pose.covariance, float)
            figs.sigma_position_m[cid] = float(np.sqrt(max(np.trace(cov[:3, :3]), 0.0)))
            figs.sigma_rotation_deg[cid] = float(np.degrees(np.sqrt(max(np.trace(cov[3:, 3:]), 0.0))))
        if fit is None and isinstance(ex.get("reprojection_rms_px"), int | float):
            figs.rms_px[cid] = float(ex["reprojection_rms_px"])
    if fit is not None:
        figs.residual_source = "observations"
        for cid, r in fit.per_camera().items():
            figs.rms_px[cid], figs.median_px[cid] = r["rms_px"], r["median_px"]
    elif figs.rms_px:
        figs.residual_source = "calibration"
    return figs


def _display_up(calibration: Calibration, ids: list[str]) -> tuple[str, float]:
    """The world axis to draw upright, and its sign: the one nearest the cameras' mean image-up direction (−y of
    each camera in the world), since most cameras are mounted level. The axes stay the world frame's."""
    up = np.sum([-np.asarray(calibration.cameras[c].R_world_camera, float)[:, 1] for c in ids], axis=0)
    k = int(np.argmax(np.abs(up)))
    return "xyz"[k], 1.0 if up[k] >= 0 else -1.0


def _nice_scale(x: float) -> float:
    """The largest of 1, 2, 5 × 10^k not above x, at least 1 (an ellipsoid is never drawn shrunk)."""
    if not math.isfinite(x) or x <= 1.0:
        return 1.0
    k = 10.0 ** math.floor(math.log10(x))
    return max(m * k for m in (1.0, 2.0, 5.0) if m * k <= x)


def ellipsoid_m(cov_m2: np.ndarray, centre_m: np.ndarray, scale: float, sigmas: float = ELLIPSOID_SIGMAS,
                n: int = 12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``sigmas``-σ ellipsoid of a 3×3 position covariance around ``centre_m``, magnified ``scale`` times:
    the x, y, z grids (n, n) of a surface."""
    vals, vecs = np.linalg.eigh(np.asarray(cov_m2, float))
    a, b = np.meshgrid(np.linspace(0.0, 2.0 * math.pi, n), np.linspace(0.0, math.pi, n))
    unit = np.stack([np.cos(a) * np.sin(b), np.sin(a) * np.sin(b), np.cos(b)], axis=-1)  # (n, n, 3)
    pts = (unit * (scale * sigmas * np.sqrt(np.maximum(vals, 0.0)))) @ vecs.T + np.asarray(centre_m, float)
    return pts[..., 0], pts[..., 1], pts[..., 2]


def _frustum_world_m(pose, cam: PinholeCamera | None, depth_m: float) -> np.ndarray:
    """Five points (centre, then the image corners at `depth_m` along the optical axis) in the world frame."""
    if cam is not None:
        corners_px = np.array([[-0.5, -0.5], [cam.width - 0.5, -0.5], [cam.width - 0.5, cam.height - 0.5],
                               [-0.5, cam.height - 0.5]])
        xy = (corners_px - [cam.cx, cam.cy]) / [cam.fx, cam.fy]
    else:
        h = math.tan(math.radians(30.0))
        xy = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
    p_cam = np.vstack([[0.0, 0.0, 0.0], np.column_stack([xy * depth_m, np.full(4, depth_m)])])
    return p_cam @ np.asarray(pose.R_world_camera, float).T + np.asarray(pose.t_world_camera, float)


def _draw_layout(fig, ax, calibration: Calibration, ids: list[str], intrinsics, fit, figs: PlotFigures) -> None:
    import matplotlib
    from matplotlib import cm, colors

    centres_m = np.array([calibration.cameras[c].t_world_camera for c in ids], float)
    pts_m = np.empty((0, 3))
    if fit is not None and len(fit.led_world_m):
        pts_m = fit.led_world_m.reshape(-1, 3)
        pts_m = pts_m[np.isfinite(pts_m).all(axis=1)]
        if len(pts_m) > MAX_WAND_POINTS:
            pts_m = pts_m[np.linspace(0, len(pts_m) - 1, MAX_WAND_POINTS).round().astype(int)]
    everything = np.vstack([centres_m, pts_m])
    extent_m = float(np.max(np.ptp(everything, axis=0))) if len(everything) > 1 else 1.0
    extent_m = extent_m if extent_m > 0 else 1.0
    depth_m = 0.06 * extent_m
    # magnify the ellipsoids so the largest is ~4 % of the scene: visible, and still not hiding its neighbours
    semi_m = [ELLIPSOID_SIGMAS * math.sqrt(max(np.linalg.eigvalsh(np.asarray(p.covariance)[:3, :3]).max(), 0.0))
              for p in (calibration.cameras[c] for c in ids) if p.covariance is not None]
    biggest_m = max(semi_m, default=0.0)
    figs.ellipsoid_scale = _nice_scale(0.04 * extent_m / biggest_m) if biggest_m > 0 else 1.0
    sig_mm = [figs.sigma_position_m[c] * 1e3 for c in ids if figs.sigma_position_m.get(c, 0.0) > 0]
    norm = colors.Normalize(vmin=0.0, vmax=max(sig_mm, default=1.0))
    cmap = matplotlib.colormaps["viridis"]
    if len(pts_m):
        ax.scatter(pts_m[:, 0], pts_m[:, 1], pts_m[:, 2], s=2.0, c="darkorange", alpha=0.4, linewidths=0,
                   depthshade=False, label=f"wand LEDs ({len(pts_m)} drawn)")
        figs.wand_points = len(pts_m)
    for cid in ids:
        pose = calibration.cameras[cid]
        s_m = figs.sigma_position_m.get(cid)
        colour = "black" if cid == calibration.reference_camera else (
            cmap(norm(s_m * 1e3)) if s_m is not None else "grey")
        f = _frustum_world_m(pose, (intrinsics or {}).get(cid), depth_m)
        for k in range(1, 5):
            ax.plot(*zip(f[0], f[k], strict=True), color=colour, lw=0.7)
        ring = f[[1, 2, 3, 4, 1]]
        ax.plot(ring[:, 0], ring[:, 1], ring[:, 2], color=colour, lw=0.7)
        if pose.covariance is not None and np.any(np.asarray(pose.covariance)[:3, :3]):
            X, Y, Z = ellipsoid_m(np.asarray(pose.covariance)[:3, :3], f[0], figs.ellipsoid_scale)
            ax.plot_surface(X, Y, Z, color=colour, alpha=0.35, linewidth=0, shade=False)
        ax.text(*(f[0] + 0.25 * depth_m), cid, fontsize=7 if len(ids) <= 30 else 5.5, color="black")
    axis, sign = _display_up(calibration, ids)
    ax.view_init(elev=22, azim=-60, vertical_axis=axis)
    lo, hi = everything.min(axis=0) - depth_m, everything.max(axis=0) + depth_m
    for k, setter in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
        setter((lo[k], hi[k]) if k != "xyz".index(axis) or sign > 0 else (hi[k], lo[k]))
    ax.set_box_aspect(hi - lo, zoom=1.15)  # equal scale on the three axes
    ax.set_xlabel("x (m)", fontsize=8)
    ax.set_ylabel("y (m)", fontsize=8)
    ax.set_zlabel("z (m)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.set_title(f"cameras (frame of camera {calibration.reference_camera}, black); "
                 f"{ELLIPSOID_SIGMAS:g}σ position ellipsoids ×{figs.ellipsoid_scale:g}", fontsize=9)
    if len(pts_m):
        ax.legend(loc="lower right", fontsize=7, markerscale=4, frameon=False)
    bar = fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap), cax=fig.add_axes((0.06, 0.07, 0.22, 0.018)),
                       orientation="horizontal")
    bar.set_label("camera colour: 1σ position (mm)", fontsize=8)
    bar.ax.tick_params(labelsize=7)


def _bar_axis(ax, ids: list[str]) -> np.ndarray:
    x = np.arange(len(ids))
    ax.set_xticks(x, ids, fontsize=7 if len(ids) <= 24 else 5, rotation=0 if len(ids) <= 24 else 90)
    ax.set_xlim(-0.7, len(ids) - 0.3)
    ax.grid(alpha=0.3, axis="y")
    ax.tick_params(axis="y", labelsize=7)
    return x


def _draw_residuals(ax, calibration: Calibration, ids: list[str], figs: PlotFigures) -> None:
    x = _bar_axis(ax, ids)
    rms = np.array([figs.rms_px.get(c, math.nan) for c in ids])
    if figs.residual_source == "none":
        ax.text(0.5, 0.5, "no residuals in the file: give --observations and --intrinsics", ha="center",
                va="center", fontsize=8, transform=ax.transAxes)
    elif figs.residual_source == "observations":
        med = np.array([figs.median_px.get(c, math.nan) for c in ids])
        ax.bar(x - 0.2, rms, 0.4, label="RMS per coordinate", color="tab:blue")
        ax.bar(x + 0.2, med, 0.4, label="median residual length", color="tab:orange")
    else:
        ax.bar(x, rms, 0.6, label="RMS per coordinate (reprojection_rms_px)", color="tab:blue")
    sig = (calibration.summary or {}).get("sigma_px")
    if isinstance(sig, int | float) and figs.residual_source != "none":
        ax.axhline(sig, color="black", lw=0.8, ls="--", label=f"σ̂ {sig:.3f} px")
    ax.set_ylabel("px", fontsize=8)
    where = {"observations": " (inliers, measured on the observations)",
             "calibration": " (inliers, from the calibration file)", "none": ""}[figs.residual_source]
    ax.set_title(f"reprojection residuals per camera{where}", fontsize=9)
    if figs.residual_source != "none":
        ax.legend(fontsize=7, loc="lower right", framealpha=0.8)


def _draw_sigmas(ax, ids: list[str], figs: PlotFigures) -> None:
    x = _bar_axis(ax, ids)
    pos_mm = np.array([figs.sigma_position_m.get(c, math.nan) * 1e3 for c in ids])
    rot_deg = np.array([figs.sigma_rotation_deg.get(c, math.nan) for c in ids])
    if not np.isfinite(pos_mm).any():
        ax.text(0.5, 0.5, "no covariances in the file", ha="center", va="center", fontsize=8,
                transform=ax.transAxes)
    ax.bar(x, pos_mm, 0.6, color="tab:green", label="position (mm)")
    ax.set_ylabel("position (mm)", fontsize=8, color="tab:green")
    twin = ax.twinx()
    twin.plot(x, rot_deg, ls="none", marker="o", ms=3, color="black", label="rotation (°)")
    twin.set_ylabel("rotation (°)", fontsize=8)
    twin.tick_params(labelsize=7)
    top = np.nanmax(rot_deg) if np.isfinite(rot_deg).any() else 1.0
    twin.set_ylim(0.0, 1.1 * top if top > 0 else 1.0)
    ax.set_title("1σ pose uncertainty per camera (√trace, relative to the reference)", fontsize=9)
    ax.set_xlabel("camera", fontsize=8)


def _clip(text: str, n: int) -> str:
    return text if len(text) <= n else text[:n - 1] + "…"


# ------------------------------------------------------------------------------------------------
def run_plot(calibration: str | Path, output: str | Path | None, observations: str | Path | None = None,
             intrinsics: str | Path | None = None, sync_tolerance_s: float = 1e-3, title: str | None = None,
             dpi: int = 100) -> tuple[PlotFigures, str]:
    """Read the files, fit the wand when observations are given, draw; returns the figures and a report."""
    from camnet.calib.formats import read_calibration, read_intrinsics, read_observations

    if observations is not None and intrinsics is None:
        raise InputError("the observations need the cameras' intrinsics to be reprojected: give --intrinsics too",
                         where="--observations")
    if not (isinstance(dpi, int) and 20 <= dpi <= 600):
        raise InputError(f"must be a whole number from 20 to 600, found {dpi!r}", where="--dpi")
    cal = read_calibration(calibration)
    intr = read_intrinsics(intrinsics) if intrinsics is not None else None
    fit = None
    if observations is not None:
        from camnet.calib.solve import SolveOptions, fit_wand

        fit = fit_wand(read_observations(observations), intr, cal, SolveOptions(sync_tolerance_s=sync_tolerance_s),
                       source=str(observations))
    out = Path(output) if output is not None else Path(calibration).with_suffix(".png")
    figs = plot_calibration(cal, out, intrinsics=intr, fit=fit, title=title, source=str(calibration), dpi=dpi)
    rms = [v for v in figs.rms_px.values() if math.isfinite(v)]
    where = {"observations": f"measured on {observations}", "calibration": "from the calibration file",
             "none": "none in the file (give --observations and --intrinsics)"}[figs.residual_source]
    lines = [f"wrote {out} ({figs.size_px[0]}×{figs.size_px[1]} px): {len(figs.cameras)} camera(s), "
             f"{ELLIPSOID_SIGMAS:g}σ ellipsoids ×{figs.ellipsoid_scale:g}"
             + (f", {figs.wand_points} wand LED positions" if figs.wand_points else "")]
    lines.append(f"residual RMS per camera {min(rms):.3f}–{max(rms):.3f} px, {where}" if rms
                 else f"residuals: {where}")
    if fit is not None and fit.missing:
        lines.append(f"calibrated cameras without observations: {', '.join(fit.missing)}")
    return figs, "\n".join(lines)
