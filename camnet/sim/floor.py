"""Ground truth for the world frame (camnet/calib/world_frame.py): a scenario's floor is z = 0 of its world, and
the frame a user would set lies on it. Renders what each method observes through the scenario's cameras, with the
scenario's pixel noise, and measures a calibration's world frame against the true one.

* `wand_on_floor_captures`: the wand laid still on the floor; the first placement at the true frame's origin
  along its +x axis, the others at random places and directions on the floor.
* `marked_point_captures`: an L-frame's three marks (origin, a point `arm_m` along +x, one `arm_m` along +y), each
  touched by LED 1 with the wand held up and pivoting on the mark.
* `floor_touch_captures`: after the session, the wand held upright with LED 2 touching the floor at spots spread
  over the floor, pivoting (what the lowest-positions method finds in the whole session).
* `frame_errors`: the estimated world against the true one, through the rigid fit of all camera centres.

Marks and spots are drawn where at least `min_views` cameras see them.
"""

from __future__ import annotations

import math

import numpy as np

from camnet.calib.formats import Calibration, Observations
from camnet.calib.score import rigid_fit
from camnet.calib.world_frame import axis_from_camera, frame_from_floor
from camnet.errors import InputError
from camnet.geometry import se3
from camnet.world.scenarios import Scenario, _wand_box

UP = np.array([0.0, 0.0, 1.0])


def floor_area(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """The floor below the volume the wand's centre moves in: (x, y) low and high corners, m."""
    lo, hi = _wand_box(sc.config)
    return lo[:2].copy(), hi[:2].copy()


def views(sc: Scenario, p_world: np.ndarray) -> int:
    """How many cameras see the world point."""
    return int(sum(bool(sc.project(cid, np.asarray(p_world, float)[None])[1][0]) for cid in sc.camera_ids))


def _floor_point(sc: Scenario, rng, min_views: int, inset: float = 0.25, tries: int = 500) -> np.ndarray:
    lo, hi = floor_area(sc)
    pad = inset * (hi - lo)
    for _ in range(tries):
        p = np.array([*rng.uniform(lo + pad, hi - pad), 0.0])
        if views(sc, p) >= min_views:
            return p
    raise InputError(f"no point of the floor below {sc.config.name}'s volume is seen by {min_views} cameras")


def true_frame(sc: Scenario, rng, *, min_views: int = 3, arm_m: float | None = None) -> np.ndarray:
    """T_frame_world of a frame on the floor: origin at a seen floor point in the middle half of the area, x at a
    random heading; the points `arm_m` (default: the wand length) along +x and +y are seen too."""
    arm = sc.wand_length_m if arm_m is None else arm_m
    for _ in range(200):
        o = _floor_point(sc, rng, min_views)
        yaw = rng.uniform(0, 2 * math.pi)
        x = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        y = np.cross(UP, x)
        if views(sc, o + arm * x) >= min_views and views(sc, o + arm * y) >= min_views:
            return frame_from_floor(UP, np.zeros(3), o, x)
    raise InputError(f"no frame of arm {arm:g} m on {sc.config.name}'s floor is seen by {min_views} cameras")


def camera_frame(sc: Scenario, camera_id: str | None = None) -> np.ndarray:
    """T_frame_world of the lowest-positions method's frame in truth: origin below the camera, x along its
    viewing direction (or image-up) on the floor."""
    cid = sc.camera_ids[0] if camera_id is None else camera_id
    T = sc.T_world_cam[cid]
    x, _ = axis_from_camera(T, UP)
    return frame_from_floor(UP, np.zeros(3), T[:3, 3], x)


def _rows(sc: Scenario, P1: np.ndarray, P2: np.ndarray | None, t_s: np.ndarray, rng) -> Observations:
    """Observation rows of LED positions per frame (P2 None: LED 1 only) with the scenario's noise."""
    cams, ts, a_all, b_all = [], [], [], []
    for cid in sc.camera_ids:
        uv1, v1 = sc.project(cid, P1)
        if P2 is None:
            uv2, v2 = np.full_like(uv1, np.nan), np.zeros(len(P1), dtype=bool)
        else:
            uv2, v2 = sc.project(cid, P2)
        k = sc.intrinsics[cid]
        a = np.where(v1[:, None], uv1 + rng.normal(0.0, sc.config.sigma_px, uv1.shape), np.nan)
        b = np.where(v2[:, None], uv2 + rng.normal(0.0, sc.config.sigma_px, uv2.shape), np.nan)
        for arr in (a, b):
            ok = np.isfinite(arr[:, 0])
            ok[ok] = ~k.in_image(arr[ok])
            arr[ok] = np.nan
        keep = np.isfinite(a[:, 0]) | np.isfinite(b[:, 0])
        cams.append(np.full(int(keep.sum()), cid, dtype=object))
        ts.append(t_s[keep])
        a_all.append(a[keep])
        b_all.append(b[keep])
    return Observations(np.concatenate(cams), np.concatenate(ts), np.concatenate(a_all),
                        np.concatenate(b_all)).sorted_by_time()


def _times(sc: Scenario, n: int, start_s: float) -> np.ndarray:
    return start_s + np.arange(n) / sc.config.rate_hz


def wand_on_floor_captures(sc: Scenario, T_frame_world: np.ndarray, rng, *, placements: int = 3,
                           frames: int = 10, led_height_m: float = 0.0, min_views: int = 3,
                           reach_wands: float = 4.0) -> tuple[list[Observations], list[tuple[np.ndarray, np.ndarray]]]:
    """Observations of the wand lying still on the floor (LED centres `led_height_m` above it), one set per
    placement, and the true LED positions (world). Placement 1: LED 1 at the frame's origin, LED 2 along +x; the
    others at random places within `reach_wands` wand lengths of the origin (where one lays a wand around a
    mark, in a corridor as in a hall) and headings, the last drawn again until all LEDs spread across as well as
    along (spread ratio ≥ 0.3)."""
    T_world_frame = se3.inverse(T_frame_world)
    o, x = T_world_frame[:3, 3], T_world_frame[:3, 0]
    L = sc.wand_length_m
    reach_m = reach_wands * L
    lift = np.array([0.0, 0.0, led_height_m])
    truth = [(o + lift, o + L * x + lift)]
    for _ in range(1000):
        if len(truth) == placements:
            break
        r, az = reach_m * math.sqrt(rng.uniform()), rng.uniform(0, 2 * math.pi)
        a = o + r * np.array([math.cos(az), math.sin(az), 0.0])
        yaw = rng.uniform(0, 2 * math.pi)
        b = a + L * np.array([math.cos(yaw), math.sin(yaw), 0.0])
        if views(sc, a) < min_views or views(sc, b) < min_views:
            continue
        # a user spreads the placements over the floor: the LEDs' second principal spread at least 0.3 × the first
        s = np.linalg.svd(np.array([p for pl in [*truth, (a, b)] for p in pl])[:, :2]
                          - np.mean([p for pl in [*truth, (a, b)] for p in pl], axis=0)[:2], compute_uv=False)
        if len(truth) + 1 == placements and s[1] < 0.3 * s[0]:
            continue
        truth.append((a + lift, b + lift))
    if len(truth) < placements:
        raise InputError(f"no {placements} spread placements of the wand on {sc.config.name}'s floor are seen by "
                         f"{min_views} cameras")
    out = []
    for i, (a, b) in enumerate(truth):
        t = _times(sc, frames, 1000.0 + 100.0 * i)
        out.append(_rows(sc, np.repeat(a[None], frames, 0), np.repeat(b[None], frames, 0), t, rng))
    return out, truth


def _pivoting(rng, base: np.ndarray, length_m: float, frames: int, max_tilt_deg: float) -> np.ndarray:
    """The other end of a wand standing on `base`, tilted up to `max_tilt_deg` from vertical, per frame."""
    tilt = np.radians(rng.uniform(0, max_tilt_deg, frames))
    az = rng.uniform(0, 2 * math.pi, frames)
    u = np.column_stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
    return base + length_m * u


def marked_point_captures(sc: Scenario, T_frame_world: np.ndarray, rng, *, arm_m: float | None = None,
                          frames: int = 10, led_height_m: float = 0.0
                          ) -> tuple[list[Observations], list[np.ndarray]]:
    """Observations of an L-frame's three marks (origin, `arm_m` along +x, `arm_m` along +y; default the wand
    length), each touched by LED 1 (its centre `led_height_m` above the mark) with the wand pivoting on it, and
    the marks' true positions (world)."""
    arm = sc.wand_length_m if arm_m is None else arm_m
    T_world_frame = se3.inverse(T_frame_world)
    o, x, y = T_world_frame[:3, 3], T_world_frame[:3, 0], T_world_frame[:3, 1]
    marks = [o, o + arm * x, o + arm * y]
    out = []
    for i, m in enumerate(marks):
        p1 = np.repeat((m + led_height_m * UP)[None], frames, 0)
        out.append(_rows(sc, p1, _pivoting(rng, p1[0], sc.wand_length_m, frames, 30.0),
                         _times(sc, frames, 2000.0 + 100.0 * i), rng))
    return out, marks


def floor_touch_captures(sc: Scenario, rng, *, spots: int = 8, frames: int = 10, led_height_m: float = 0.0,
                         min_views: int = 3, start_s: float | None = None) -> tuple[Observations, np.ndarray]:
    """Observations of the wand held upright (within 30°) with LED 2 on the floor at `spots` places spread over
    the floor area, pivoting, timed after the session; and the spots (world)."""
    t0 = float(sc.frame_times_s[-1]) + 10.0 if start_s is None else start_s
    pts = np.array([_floor_point(sc, rng, min_views, inset=0.1) for _ in range(spots)])
    rows = []
    for i, p in enumerate(pts):
        p2 = np.repeat((p + led_height_m * UP)[None], frames, 0)
        p1 = _pivoting(rng, p2[0], sc.wand_length_m, frames, 30.0)
        rows.append(_rows(sc, p1, p2, _times(sc, frames, t0 + 10.0 * i), rng))
    return concat(rows), pts


def concat(parts: list[Observations]) -> Observations:
    return Observations(np.concatenate([o.camera_id for o in parts]), np.concatenate([o.timestamp for o in parts]),
                        np.concatenate([o.uv1 for o in parts]), np.concatenate([o.uv2 for o in parts])
                        ).sorted_by_time()


def frame_errors(estimate: Calibration, sc: Scenario, T_frame_world: np.ndarray) -> dict:
    """The estimated world frame against the true one (`T_frame_world`, a frame on the floor z = 0).

    The estimate's cameras are fitted rigidly onto the true ones in the true frame (Kabsch on the centres), so
    the figures are the frame's errors with the calibration's own shape error averaged out:
    `floor_tilt_deg` (between the estimated and true z), `height_mm` (of the estimated floor above the true one
    at the floor area's centre, signed), `axis_deg` (the estimated x on the true floor against the true x) and
    `origin_mm` (the estimated origin's distance from the true one)."""
    ids = [c for c in sc.camera_ids if c in estimate.cameras]
    A = np.array([estimate.cameras[c].t_world_camera for c in ids])
    B = np.array([(T_frame_world @ sc.T_world_cam[c])[:3, 3] for c in ids])
    R, t = rigid_fit(A, B)
    fit_rms = float(np.sqrt(np.mean(np.sum((A @ R.T + t - B) ** 2, axis=1))))
    z = R[:, 2]
    tilt = math.degrees(math.acos(np.clip(z[2], -1.0, 1.0)))
    lo, hi = floor_area(sc)
    centre = (T_frame_world @ np.array([*(0.5 * (lo + hi)), 0.0, 1.0]))[:3]
    height = float(z @ (t - centre) / z[2])  # the estimated floor's height above the true one over the centre
    xh = R[:, 0] - R[2, 0] * UP
    axis = math.degrees(math.atan2(xh[1], xh[0]))
    return {"floor_tilt_deg": tilt, "height_mm": 1e3 * height, "axis_deg": abs(axis),
            "origin_mm": 1e3 * float(np.linalg.norm(t)), "camera_fit_rms_mm": 1e3 * fit_rms}
