"""Score a calibration against ground truth.

Errors are computed (a) in the reference camera's frame, with no fitting: both truth and estimate are
re-expressed relative to the estimate's reference camera, so the reference's own error is zero by
definition and every other error is relative to it; and (b) after the best rigid fit (Kabsch on camera
centres, no scale: the wand makes scale observable). With covariances, the normalised estimation error
squared (NEES) per camera uses the error in the reference frame and the 6×6 [centre, rotation] covariance;
its mean over cameras should be near 6 when the covariances describe the real errors.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from camnet.calib.formats import Calibration, atomic_write_json, read_calibration, sorted_ids
from camnet.errors import InputError
from camnet.geometry import se3, so3


def _relative_to(calib: Calibration, ref: str) -> dict[str, np.ndarray]:
    T_world_ref = calib.cameras[ref].T_world_camera
    T_ref_world = se3.inverse(T_world_ref)
    return {cid: T_ref_world @ c.T_world_camera for cid, c in calib.cameras.items()}


def rigid_fit(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R, t minimising Σ‖R a + t − b‖² (Kabsch, no scale)."""
    ca, cb = A.mean(0), B.mean(0)
    H = (A - ca).T @ (B - cb)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, cb - R @ ca


def score(truth: Calibration, estimate: Calibration) -> dict:
    ref = estimate.reference_camera
    if ref not in truth.cameras:
        raise InputError(f"the estimate's reference camera {ref!r} is not in the ground truth")
    common = [c for c in sorted_ids(estimate.cameras) if c in truth.cameras]
    if not common:
        raise InputError("the estimate and the ground truth share no camera")
    T_true = _relative_to(truth, ref)
    T_est = _relative_to(estimate, ref)
    per = {}
    nees = []
    for cid in common:
        Tt, Te = T_true[cid], T_est[cid]
        dt = Te[:3, 3] - Tt[:3, 3]
        dth = so3.log(Te[:3, :3] @ Tt[:3, :3].T)  # world-axes rotation error, as the covariance is
        entry = {"translation_error_m": float(np.linalg.norm(dt)),
                 "rotation_error_deg": float(np.degrees(np.linalg.norm(dth)))}
        cov = estimate.cameras[cid].covariance
        if cov is not None and cid != ref:
            # the estimate's covariance is in its world frame; errors here are in the reference's frame
            R_ref_world = se3.inverse(estimate.cameras[ref].T_world_camera)[:3, :3]
            G = np.zeros((6, 6))
            G[:3, :3] = R_ref_world
            G[3:, 3:] = R_ref_world
            S = G @ cov @ G.T
            e = np.concatenate([dt, dth])
            try:
                v = float(e @ np.linalg.solve(S, e))
                entry["nees"] = v
                nees.append(v)
            except np.linalg.LinAlgError:
                pass
        per[cid] = entry
    # rigid fit on camera centres (all common cameras)
    A = np.array([T_est[c][:3, 3] for c in common])
    B = np.array([T_true[c][:3, 3] for c in common])
    if len(common) >= 3:
        R, t = rigid_fit(A, B)
    else:
        R, t = np.eye(3), np.zeros(3)
    fit_t, fit_r = [], []
    for cid in common:
        c_fit = R @ T_est[cid][:3, 3] + t
        R_fit = R @ T_est[cid][:3, :3]
        et = float(np.linalg.norm(c_fit - T_true[cid][:3, 3]))
        er = float(np.degrees(so3.angle_between(R_fit, T_true[cid][:3, :3])))
        per[cid]["fitted_translation_error_m"] = et
        per[cid]["fitted_rotation_error_deg"] = er
        fit_t.append(et)
        fit_r.append(er)
    nonref = [c for c in common if c != ref]
    te = np.array([per[c]["translation_error_m"] for c in nonref]) if nonref else np.zeros(0)
    re = np.array([per[c]["rotation_error_deg"] for c in nonref]) if nonref else np.zeros(0)

    def rmse(x):
        return float(np.sqrt(np.mean(np.square(x)))) if len(x) else math.nan

    out = {
        "reference_camera": ref,
        "cameras_scored": len(common),
        "cameras_in_truth": len(truth.cameras),
        "missing_from_estimate": [c for c in sorted_ids(truth.cameras) if c not in estimate.cameras],
        "translation_rmse_m": rmse(te),
        "rotation_rmse_deg": rmse(re),
        "translation_max_m": float(te.max()) if len(te) else math.nan,
        "rotation_max_deg": float(re.max()) if len(re) else math.nan,
        "fitted_translation_rmse_m": rmse(np.array(fit_t)),
        "fitted_rotation_rmse_deg": rmse(np.array(fit_r)),
        "per_camera": per,
    }
    if nees:
        out["mean_nees"] = float(np.mean(nees))
        out["nees_expected"] = 6.0
        out["nees_ratio"] = float(np.mean(nees) / 6.0)
    return out


def format_score(s: dict) -> str:
    lines = [f"{'camera':>8} {'t err mm':>9} {'R err deg':>9} {'fit t mm':>9} {'fit R deg':>9} {'NEES':>7}"]
    for cid, e in s["per_camera"].items():
        nees = e.get("nees")
        lines.append(f"{cid:>8} {1000 * e['translation_error_m']:9.2f} {e['rotation_error_deg']:9.4f} "
                     f"{1000 * e['fitted_translation_error_m']:9.2f} {e['fitted_rotation_error_deg']:9.4f} "
                     f"{'' if nees is None else f'{nees:7.2f}'}")
    lines.append(f"reference {s['reference_camera']}: {s['cameras_scored']}/{s['cameras_in_truth']} cameras; "
                 f"translation RMSE {1000 * s['translation_rmse_m']:.2f} mm, rotation RMSE "
                 f"{s['rotation_rmse_deg']:.4f}° (reference frame, no fit); after rigid fit "
                 f"{1000 * s['fitted_translation_rmse_m']:.2f} mm, {s['fitted_rotation_rmse_deg']:.4f}°")
    if "mean_nees" in s:
        lines.append(f"mean NEES {s['mean_nees']:.2f} (expected 6; ratio {s['nees_ratio']:.2f})")
    if s["missing_from_estimate"]:
        lines.append(f"not in the estimate: {', '.join(s['missing_from_estimate'])}")
    return "\n".join(lines)


def run_score(ground_truth: str | Path, estimate: str | Path, json_out: str | Path | None = None) -> str:
    s = score(read_calibration(ground_truth), read_calibration(estimate))
    if json_out:
        atomic_write_json(json_out, s)
    return format_score(s)


__all__ = ["format_score", "rigid_fit", "run_score", "score"]
