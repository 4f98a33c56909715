"""A multi-view test world with ground truth: textured planar scenes seen by many cameras (docs/scenes.md).

`make_scene(kind, n_views, seed)` builds a scene of textured rectangles ("building", "room", "courtyard") and
cameras around and inside it, each with its own focal length, principal point and lens distortion, deterministic
by seed. `render_view` renders what a camera sees: a grey uint8 image with distortion, blur and sensor noise. The
truth comes with it: the cameras (`SceneView`), `surface_points`, `visible` (in the image, in front, not hidden by a
nearer surface), `backproject` (the surface point a pixel sees, for the true correspondence of a feature),
`view_overlap` and `true_vision_graph`.

Rendering (`render_view`):

1. Each plane is a homography of its texture: the texel → canvas-pixel homography H = K [R e_u/w, R e_v/h, R(o - C)
   + ½(…)] is inverted once per plane and applied to the canvas pixels its clipped outline covers. With K's last
   row (0, 0, 1), the third coordinate of H⁻¹(u, v, 1) is exactly 1 / depth, so the z-buffer keeps, per pixel, the
   plane with the largest 1/depth: occlusion is exact per pixel, from the ray-plane intersection.
2. Anti-aliasing by a mip pyramid (cv2.pyrDown) and trilinear sampling: the texel footprint of a pixel, the
   singular values σ_max ≥ σ_min of the Jacobian of H⁻¹ (closed form per pixel), picks the level
   log2 max(σ_min, σ_max / 2), so a far or oblique surface is sampled from a texture already low-passed to the
   pixel grid and does not alias into false features (at most 2 level texels per pixel along a foreshortened axis,
   which the pyramid's Gaussian absorbs, instead of blurring the other axis by the whole foreshortening).
   cv2.warpPerspective samples one level for the whole plane, and an oblique facade spans many footprints, so the
   same homography's coordinates are sampled with cv2.remap, level by level, at the pixels that need each level.
3. The canvas is the ideal (undistorted) image with the camera's K, sized to hold every ideal pixel the distorted
   image needs. The distorted image samples it by cv2.remap at, for each distorted pixel, its undistorted location
   under camnet's own distortion model (PinholeCamera.distort inverted by Newton steps; < 1e-4 px with the float32
   maps remap takes), so `PinholeCamera.project` of a surface point lands on that point's texel.
4. A Gaussian blur of σ = `BLUR_SIGMA_PX` (the optics) and Gaussian sensor noise of `noise_sigma` grey levels.

A 640 × 480 view renders in 0.04-0.09 s once the textures it sees are drawn; its first render, which draws them
(textures are drawn on first use) and its camera's distortion map, takes 0.1-0.3 s (docs/scenes.md).

Defaults and why: focal lengths 0.85 × width ± 20 % (a 60° webcam-like field of view, varied as the paper's
autofocus camera set), square pixels, principal point at the centre ± 3 px, k1 ∈ [-0.12, 0.02] and k2 ∈ [-0.02,
0.04] (a few pixels at the corners, as a webcam), p1 = p2 = k3 = 0; noise 2 grey levels. The vision-graph rule is
in `true_vision_graph`.

World frame: metres, z up. Camera frames and pixels follow docs/conventions.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property, lru_cache, partial
from pathlib import Path

import cv2
import numpy as np

from camnet.calib.formats import GROUND_TRUTH_FORMAT, atomic_write_json, sorted_ids, write_intrinsics
from camnet.errors import InputError
from camnet.geometry import so3
from camnet.geometry.camera import PinholeCamera
from camnet.world import textures
from camnet.world.scenarios import look_rotation

KINDS = ("building", "room", "courtyard")
NEAR_M = 0.05  # nothing nearer than this to a camera is imaged
BLUR_SIGMA_PX = 0.7  # optics: the render's Gaussian blur
F_OVER_WIDTH = 0.85  # nominal focal length / image width: a ~60° horizontal field of view
F_SPREAD = 0.2  # focal lengths f_nominal × U(1 - F_SPREAD, 1 + F_SPREAD)
PRINCIPAL_JITTER_PX = 3.0
K1_RANGE = (-0.12, 0.02)
K2_RANGE = (-0.02, 0.04)
MIN_OVERLAP = 0.10  # true_vision_graph: the share of each image both views must see alike (see there)
MAX_TILT = 2.5  # view_overlap: "alike" (see there)
MAX_SCALE_RATIO = 4.0
MAX_INCIDENCE_DEG = 80.0
OVERLAP_GRID = (32, 24)  # rays per view (columns, rows) sampling what it images
_KIND_CODE = {"building": 1, "room": 2, "courtyard": 3}
_CONNECT_ROUNDS = 50


# --------------------------------------------------------------------------------------------
# Types
# --------------------------------------------------------------------------------------------
class TexturedPlane:
    """A textured parallelogram, visible from its front only.

    `corners_world` (4, 3) are the texture's top-left, top-right, bottom-right and bottom-left corners in the world
    (metres); `texture` (h, w) uint8, or a function of no arguments that draws it, called once on first use (so a
    scene's geometry and vision graph cost nothing of its textures). Seen from the front the texture reads as an
    image (row 0 along corners 0→1 at the top, column 0 along corners 0→3 on the left), so the front normal is
    (c3 - c0) × (c1 - c0), normalised. Texel (s, t) (integers at texel centres) is the world point
    c0 + (s + ½)/w (c1 - c0) + (t + ½)/h (c3 - c0)."""

    def __init__(self, corners_world: np.ndarray, texture: np.ndarray | Callable[[], np.ndarray],
                 name: str = "") -> None:
        self.name = name
        c = np.array(corners_world, dtype=float)
        if c.shape != (4, 3) or not np.all(np.isfinite(c)):
            raise InputError(f"plane {name!r}: corners_world must be 4×3 finite numbers, found shape {c.shape}")
        e_u, e_v = c[1] - c[0], c[3] - c[0]
        size = max(np.linalg.norm(e_u), np.linalg.norm(e_v))
        if np.linalg.norm(np.cross(e_u, e_v)) < 1e-9 * max(size, 1e-9) ** 2:
            raise InputError(f"plane {name!r}: the corners are degenerate (no area)")
        if np.linalg.norm(c[2] - (c[1] + e_v)) > 1e-6 * size:
            raise InputError(f"plane {name!r}: the corners are not a parallelogram (c2 must be c1 + c3 - c0, "
                             f"off by {np.linalg.norm(c[2] - (c[1] + e_v)):.3g} m)")
        c.setflags(write=False)
        self.corners_world = c
        self._texture_source = texture
        if not callable(texture):
            _ = self.texture  # check it now

    def __repr__(self) -> str:
        return f"TexturedPlane(name={self.name!r}, corners_world={self.corners_world.tolist()!r})"

    @cached_property
    def texture(self) -> np.ndarray:
        src = self._texture_source
        tex = np.asarray(src() if callable(src) else src)
        if tex.ndim != 2 or tex.dtype != np.uint8 or min(tex.shape) < 2:
            raise InputError(f"plane {self.name!r}: texture must be a 2-D uint8 image of at least 2×2 texels, "
                             f"found {tex.dtype} of shape {tex.shape}")
        tex = np.ascontiguousarray(tex)
        tex.setflags(write=False)
        return tex

    @property
    def normal(self) -> np.ndarray:
        c = self.corners_world
        n = np.cross(c[3] - c[0], c[1] - c[0])
        return n / np.linalg.norm(n)

    @property
    def area_m2(self) -> float:
        c = self.corners_world
        return float(np.linalg.norm(np.cross(c[1] - c[0], c[3] - c[0])))

    @cached_property
    def mips(self) -> tuple[np.ndarray, ...]:
        """The texture's Gaussian pyramid: level L texel i is centred on level-0 texel 2^L i (cv2.pyrDown)."""
        levels = [self.texture]
        while min(levels[-1].shape) >= 16:
            levels.append(cv2.pyrDown(levels[-1]))
        return tuple(levels)


@dataclass(frozen=True, eq=False)
class SceneView:
    """A camera of the scene: its name (the camera id in the written files), intrinsics and pose."""

    name: str
    camera: PinholeCamera
    T_world_cam: np.ndarray  # (4, 4)


@dataclass(frozen=True, eq=False)
class TexturedScene:
    """Planes and the views that see them. `sky_grey`: the grey level of what no plane covers (a smooth gradient
    with the ray's elevation around it, featureless)."""

    kind: str
    seed: int
    views: list[SceneView]
    planes: list[TexturedPlane]
    sky_grey: float = 200.0
    # view_overlap's full matrices by grid: a scene is a value (its lists are not to be changed once made)
    _overlap: dict = field(default_factory=dict, init=False, repr=False)

    @cached_property
    def _geometry(self) -> _Planes:
        return _Planes.of(self.planes)


@dataclass(frozen=True)
class _Planes:
    """The planes as arrays (P, 3): corner 0, edge vectors, front normal, and the dual edge vectors that give a
    point's parallelogram coordinates a = (X - o)·d_u, b = (X - o)·d_v, inside when both are in [0, 1]."""

    origin: np.ndarray
    e_u: np.ndarray
    e_v: np.ndarray
    normal: np.ndarray
    d_u: np.ndarray
    d_v: np.ndarray
    # [normal; d_u; d_v] (3P, 3) and their dot products with the origin: X @ basis.T - offset gives, in one matrix
    # product (one BLAS call: BLAS threads cost more to start than these products take), every point's signed
    # distance and parallelogram coordinates for every plane
    basis: np.ndarray
    offset: np.ndarray

    def coords(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(m, P) each: signed distance to the plane (front positive), and the coordinates a, b."""
        k = len(self.origin)
        r = X @ self.basis.T - self.offset
        return r[:, :k], r[:, k:2 * k], r[:, 2 * k:]

    @classmethod
    def of(cls, planes: list[TexturedPlane]) -> _Planes:
        c = np.array([p.corners_world for p in planes]).reshape(-1, 4, 3)
        o, e_u, e_v = c[:, 0], c[:, 1] - c[:, 0], c[:, 3] - c[:, 0]
        n = np.cross(e_v, e_u)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        uu, uv, vv = (e_u * e_u).sum(1), (e_u * e_v).sum(1), (e_v * e_v).sum(1)
        det = uu * vv - uv * uv
        d_u = (vv[:, None] * e_u - uv[:, None] * e_v) / det[:, None]
        d_v = (uu[:, None] * e_v - uv[:, None] * e_u) / det[:, None]
        basis = np.concatenate([n, d_u, d_v])
        offset = (basis * np.concatenate([o, o, o])).sum(1)
        return cls(o, e_u, e_v, n, d_u, d_v, basis, offset)


# --------------------------------------------------------------------------------------------
# Geometry: projection, rays, visibility
# --------------------------------------------------------------------------------------------
def _view(scene: TexturedScene, i: int) -> SceneView:
    if not 0 <= i < len(scene.views):
        raise InputError(f"view {i} does not exist: the scene has {len(scene.views)} views (0..{len(scene.views) - 1})")
    return scene.views[i]


def project(scene: TexturedScene, i: int, X_world: np.ndarray) -> np.ndarray:
    """Distorted pixels (n, 2) of world points in view i (NaN for points not in front of the camera)."""
    v = _view(scene, i)
    X = np.asarray(X_world, dtype=float).reshape(-1, 3)
    p_cam = (X - v.T_world_cam[:3, 3]) @ v.T_world_cam[:3, :3]
    front = p_cam[:, 2] > NEAR_M
    uv = np.full((len(X), 2), np.nan)
    uv[front] = v.camera.project(p_cam[front])
    return uv


def _cast(g: _Planes, C: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First front face hit by each ray C + λ D (λ > NEAR_M in units of D): (λ, plane index), inf / -1 for none."""
    sd_C, oc_u, oc_v = (x[0] for x in g.coords(C[None, :]))  # sd_C > 0: C on the front side
    k = len(g.origin)
    r = D @ g.basis.T
    den, du, dv = r[:, :k], r[:, k:2 * k], r[:, 2 * k:]
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = -sd_C[None, :] / den
    ok = (den < -1e-12) & (sd_C[None, :] > 0) & (lam > NEAR_M)
    a = oc_u[None, :] + lam * du
    b = oc_v[None, :] + lam * dv
    ok &= (a >= 0) & (a <= 1) & (b >= 0) & (b <= 1)
    lam = np.where(ok, lam, np.inf)
    best = np.argmin(lam, axis=1) if lam.shape[1] else np.zeros(len(D), dtype=int)
    lam_best = lam[np.arange(len(D)), best] if lam.shape[1] else np.full(len(D), np.inf)
    return lam_best, np.where(np.isfinite(lam_best), best, -1)


def backproject(scene: TexturedScene, i: int, uv_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The surface point each distorted pixel of view i sees, and its plane: ((n, 3) world points, (n,) plane
    index), NaN and -1 where the pixel sees no plane. With `project` into another view and `visible` there, this is
    the true correspondence of a feature."""
    v = _view(scene, i)
    uv = np.asarray(uv_px, dtype=float).reshape(-1, 2)
    xy = v.camera.undistort_pixels(uv)
    D = np.column_stack([xy, np.ones(len(xy))]) @ v.T_world_cam[:3, :3].T
    C = v.T_world_cam[:3, 3]
    lam, plane = _cast(scene._geometry, C, D)
    X = np.full((len(uv), 3), np.nan)
    hit = plane >= 0
    X[hit] = C + lam[hit, None] * D[hit]
    return X, plane


def visible(scene: TexturedScene, i: int, X_world: np.ndarray, *, margin_px: float = 0.0) -> np.ndarray:
    """(n,) bool: view i images the point — in front (z > NEAR_M), inside the image (`margin_px` from its border),
    not behind a front face of a plane nearer along the ray, and, for a point on a plane, on that plane's front
    side (planes are seen from the front only, as `render_view` draws them)."""
    v = _view(scene, i)
    cam = v.camera
    X = np.asarray(X_world, dtype=float).reshape(-1, 3)
    C = v.T_world_cam[:3, 3]
    p_cam = (X - C) @ v.T_world_cam[:3, :3]
    ok = p_cam[:, 2] > NEAR_M
    idx = np.flatnonzero(ok)
    pc = p_cam[idx]
    uv = cam.project(pc)
    # distortion polynomials fold back far outside the image: the undistorted point must be near the image too
    ideal = cam.normalized_to_pixel(pc[:, :2] / pc[:, 2:3])
    inside = cam.in_image(uv, margin_px=margin_px) & cam.in_image(ideal, margin_px=-0.25 * cam.width)
    idx = idx[inside]
    ok[:] = False
    if len(idx) == 0:
        return ok
    g = scene._geometry
    Xs = X[idx]
    tol = 1e-7 * max(1.0, float(np.abs(g.origin).max(initial=1.0)))
    sd_C, oc_u, oc_v = (x[0] for x in g.coords(C[None, :]))  # sd_C > 0: the camera sees the plane's front
    sd_X, rel_u, rel_v = g.coords(Xs)  # (m, P)
    in_bounds = (rel_u >= -1e-9) & (rel_u <= 1 + 1e-9) & (rel_v >= -1e-9) & (rel_v <= 1 + 1e-9)
    on_plane = (np.abs(sd_X) < tol) & in_bounds
    back = (on_plane & (sd_C[None, :] <= tol)).any(1)
    # a front face between the camera and the point: the segment C→X crosses it inside its bounds
    crosses = (sd_C[None, :] > tol) & (sd_X < -tol)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = sd_C[None, :] / (sd_C[None, :] - sd_X)
    a = oc_u[None, :] + lam * (rel_u - oc_u[None, :])
    b = oc_v[None, :] + lam * (rel_v - oc_v[None, :])
    occluded = (crosses & (a >= 0) & (a <= 1) & (b >= 0) & (b <= 1)).any(1)
    ok[idx] = ~back & ~occluded
    return ok


def surface_points(scene: TexturedScene, n: int, seed: int) -> np.ndarray:
    """(n, 3) points uniform by area over all planes, deterministic by seed."""
    return _surface_samples(scene, n, seed)[0]


def _surface_samples(scene: TexturedScene, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    if n < 0:
        raise InputError(f"the number of surface points must be ≥ 0, found {n}")
    rng = np.random.default_rng(seed)
    g = scene._geometry
    area = np.array([p.area_m2 for p in scene.planes])
    plane = rng.choice(len(area), size=n, p=area / area.sum())
    ab = rng.random((n, 2))
    X = g.origin[plane] + ab[:, :1] * g.e_u[plane] + ab[:, 1:] * g.e_v[plane]
    return X, plane


def _grid_pixels(cam: PinholeCamera, grid: tuple[int, int]) -> np.ndarray:
    gx, gy = grid
    u = (np.arange(gx) + 0.5) * cam.width / gx - 0.5
    v = (np.arange(gy) + 0.5) * cam.height / gy - 0.5
    return np.stack(np.meshgrid(u, v), -1).reshape(-1, 2)


def _surface_jacobians(view: SceneView, X: np.ndarray, e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
    """(m, 2, 2): d(ideal pixel)/d(α, β) at X + α e1 + β e2 (e1, e2 orthonormal in the point's plane): how the view
    images a small patch of surface there (distortion left out: it changes the patch by a few per cent)."""
    R_wc, C = view.T_world_cam[:3, :3], view.T_world_cam[:3, 3]
    p = (X - C) @ R_wc
    z = p[:, 2]
    cam = view.camera
    d1, d2 = e1 @ R_wc, e2 @ R_wc  # the surface axes in the camera frame
    J = np.empty((len(X), 2, 2))
    for k, d in enumerate((d1, d2)):
        J[:, 0, k] = cam.fx * (d[:, 0] - p[:, 0] / z * d[:, 2]) / z
        J[:, 1, k] = cam.fy * (d[:, 1] - p[:, 1] / z * d[:, 2]) / z
    return J


def view_overlap(scene: TexturedScene, *, grid: tuple[int, int] = OVERLAP_GRID, alike: bool = True,
                 rows: list[int] | None = None, cols: list[int] | None = None) -> np.ndarray:
    """O[i, j] (n × n): the share of view i's image whose surface view j images too, and (with `alike`) alike.

    View i's image is sampled by a `grid` of rays (columns × rows, at cell centres); a ray's first surface point
    counts for j when `visible` in j and, with `alike`, imaged alike by both views. Alike is about the local affine
    map A between the two images of the surface around the point (A = J_j J_i⁻¹, J the image of a small surface
    patch), whose singular values s1 ≥ s2 are what local features must be invariant to:
    * the transition tilt s1 / s2 ≤ MAX_TILT (2.5): SIFT matches across tilts up to about 2-2.5 (Morel and Yu,
      ASIFT, 2009); a surface seen from two directions at similar obliquity (the same facade from its two ends)
      has a small transition tilt and does match, two very different obliquities do not;
    * the scale change √(s1 s2) within MAX_SCALE_RATIO (4×) either way;
    * neither view sees the surface more obliquely than MAX_INCIDENCE_DEG (80°) from its normal: at grazing angles
      a wall fills pixels but shows nothing, and perspective varies within a feature's patch.
    O[i, i] is the share of view i covered by any plane. O is asymmetric: a wide view containing a narrow one has
    a small O[wide, narrow] and a large O[narrow, wide]. `rows`, `cols`: only those entries (the rest NaN)."""
    n = len(scene.views)
    full = rows is None and cols is None
    key = (tuple(grid), bool(alike))
    if full and key in scene._overlap:
        return scene._overlap[key].copy()
    rows = list(range(n)) if rows is None else list(rows)
    cols = list(range(n)) if cols is None else list(cols)
    overlap = np.full((n, n), np.nan)
    m = grid[0] * grid[1]
    g = scene._geometry
    hits, owner, planes, jac = [], [], [], []
    e1_all = g.e_u / np.linalg.norm(g.e_u, axis=1, keepdims=True)
    e2_all = np.cross(g.normal, e1_all)
    for i in rows:
        X, plane = backproject(scene, i, _grid_pixels(scene.views[i].camera, grid))
        hit = plane >= 0
        hits.append(X[hit])
        planes.append(plane[hit])
        owner.append(np.full(int(hit.sum()), i))
        jac.append(_surface_jacobians(scene.views[i], X[hit], e1_all[plane[hit]], e2_all[plane[hit]]))
    H, own, pl = np.concatenate(hits), np.concatenate(owner), np.concatenate(planes)
    J_own_inv = np.linalg.inv(np.concatenate(jac))
    centres = np.array([v.T_world_cam[:3, 3] for v in scene.views])
    nrm = g.normal[pl]
    ray = H - centres[own]
    cos_min = math.cos(math.radians(MAX_INCIDENCE_DEG))
    ok_own = -(ray * nrm).sum(1) >= cos_min * np.linalg.norm(ray, axis=1)
    for j in cols:
        ok = visible(scene, j, H)
        if alike:
            ray = H - centres[j]
            ok &= ok_own & (-(ray * nrm).sum(1) >= cos_min * np.linalg.norm(ray, axis=1))
            A = _surface_jacobians(scene.views[j], H, e1_all[pl], e2_all[pl]) @ J_own_inv
            frob2 = (A * A).sum((1, 2))
            det = np.abs(A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] * A[:, 1, 0])
            s1 = np.sqrt(0.5 * (frob2 + np.sqrt(np.maximum(frob2 * frob2 - 4 * det * det, 0.0))))
            s2 = det / np.maximum(s1, 1e-300)
            scale = np.sqrt(det)
            ok &= (s1 <= MAX_TILT * s2) & (scale <= MAX_SCALE_RATIO) & (scale >= 1 / MAX_SCALE_RATIO)
        counts = np.bincount(own[ok], minlength=n)
        overlap[rows, j] = counts[rows] / m
    for i in rows:
        if i in cols:
            overlap[i, i] = (own == i).sum() / m
    if full:
        scene._overlap[key] = overlap.copy()
    return overlap


def true_vision_graph(scene: TexturedScene, *, min_overlap: float = MIN_OVERLAP,
                      grid: tuple[int, int] = OVERLAP_GRID) -> set[tuple[int, int]]:
    """Edges (i, j), i < j, between views that share enough imaged surface: min(O[i, j], O[j, i]) ≥ `min_overlap`
    with O = view_overlap(scene) — at least that share of *each* image shows surface the other view images too,
    with a local affine change that features survive (`view_overlap` says what "alike" means).

    Why this rule: an edge means two cameras can be calibrated together from features they both see, which needs
    the shared surface to fill a real part of both images (a pair where one view's shared part is a few pixels
    cannot be matched, however large it is in the other view) and to look alike in both (the same wall seen from
    its two ends is not a shared view). Image shares rather than world areas make a far, large facade count as much
    as it shows. The default, 10 % of each image (a 32 × 24 ray grid: ≥ 77 rays of each view), is where matching
    with SIFT becomes reliable in these scenes; pairs with 0 < overlap < 10 % are the "weak" pairs, an ROC's grey
    zone (use `view_overlap` for other thresholds)."""
    if not 0 < min_overlap <= 1:
        raise InputError(f"min_overlap must be in (0, 1], found {min_overlap}")
    return _edges(view_overlap(scene, grid=grid), min_overlap)


def _edges(overlap: np.ndarray, min_overlap: float) -> set[tuple[int, int]]:
    i, j = np.nonzero(np.triu(np.minimum(overlap, overlap.T) >= min_overlap, k=1))
    return {(int(a), int(b)) for a, b in zip(i, j, strict=True)}


# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------
@lru_cache(maxsize=256)
def _distortion_map(cam: PinholeCamera) -> tuple[np.ndarray, np.ndarray, tuple[int, int, int, int]]:
    """For each distorted pixel, its ideal (undistorted) pixel, as remap maps into a canvas, and the canvas
    (x offset, y offset, width, height) in ideal pixels. PinholeCamera.undistort_pixels on a grid of every 8th
    pixel, bilinear in between, then Newton steps on camnet's own model (PinholeCamera.distort and
    distort_jacobian, the 2×2 steps in closed form) at every pixel: several times faster than undistorting
    300 000 pixels with batched solves, which any pixel not converged to 1e-9 falls back to."""
    u, v = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
    xy_d = cam.pixel_to_normalized_distorted(np.stack([u, v], -1).reshape(-1, 2))
    xy = xy_d.copy()
    if cam.has_distortion:
        # exact on a coarse grid, bilinear in between (off by ~1e-2 px), then Newton steps at every pixel
        step = 8
        gu, gv = np.meshgrid(np.arange(0, cam.width + step, step, dtype=float),
                             np.arange(0, cam.height + step, step, dtype=float))
        coarse = cam.undistort_pixels(np.stack([gu, gv], -1)).astype(np.float32)
        mu, mv = (u / step).astype(np.float32), (v / step).astype(np.float32)
        xy = np.stack([cv2.remap(np.ascontiguousarray(coarse[..., k]), mu, mv, cv2.INTER_LINEAR) for k in (0, 1)],
                      -1).reshape(-1, 2).astype(float)
        for _ in range(3):
            err = cam.distort(xy) - xy_d
            if np.abs(err).max() < 1e-10:  # ~1e-7 px
                break
            J = cam.distort_jacobian(xy)
            det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
            xy[:, 0] -= (J[:, 1, 1] * err[:, 0] - J[:, 0, 1] * err[:, 1]) / det
            xy[:, 1] -= (J[:, 0, 0] * err[:, 1] - J[:, 1, 0] * err[:, 0]) / det
        bad = ~(np.abs(cam.distort(xy) - xy_d).max(1) <= 1e-9)
        if bad.any():
            xy[bad] = cam.undistort_normalized(xy_d[bad])
    ideal = cam.normalized_to_pixel(xy)
    ox, oy = math.floor(ideal[:, 0].min()) - 2, math.floor(ideal[:, 1].min()) - 2
    wc, hc = math.ceil(ideal[:, 0].max()) - ox + 3, math.ceil(ideal[:, 1].max()) - oy + 3
    mx = (ideal[:, 0] - ox).reshape(cam.height, cam.width).astype(np.float32)
    my = (ideal[:, 1] - oy).reshape(cam.height, cam.width).astype(np.float32)
    return mx, my, (ox, oy, wc, hc)


def _clip_near(P: np.ndarray, near: float) -> np.ndarray:
    """Sutherland-Hodgman: the polygon (k, 3) in camera coordinates clipped to z ≥ near."""
    out = []
    for k in range(len(P)):
        a, b = P[k], P[(k + 1) % len(P)]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            out.append(a + (near - a[2]) / (b[2] - a[2]) * (b - a))
    return np.array(out).reshape(-1, 3)


def _sample(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of `img` at the points (x, y) (texel coordinates, replicated border), float32 (n,).
    cv2.remap takes maps of at most 32767 rows and columns: the points go in as rows of 4096."""
    n = len(x)
    cols = 4096
    rows = -(-n // cols)
    mx = np.zeros(rows * cols, np.float32)
    my = np.zeros(rows * cols, np.float32)
    mx[:n], my[:n] = x, y
    out = cv2.remap(img, mx.reshape(rows, cols), my.reshape(rows, cols), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(-1)[:n].astype(np.float32)


def _render_ideal(scene: TexturedScene, view: SceneView, canvas: tuple[int, int, int, int]
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The undistorted image on the canvas (float32 grey) and 1/depth per pixel (0 where no plane)."""
    ox, oy, wc, hc = canvas
    cam = view.camera
    R_wc = view.T_world_cam[:3, :3]
    C = view.T_world_cam[:3, 3]
    R_cw = R_wc.T
    K = np.array([[cam.fx, 0.0, cam.cx - ox], [0.0, cam.fy, cam.cy - oy], [0.0, 0.0, 1.0]])
    # the sky: a smooth gradient with the ray's elevation
    us = np.arange(wc, dtype=np.float32)
    vs = np.arange(hc, dtype=np.float32)
    dz = (R_wc[2, 0] * (us[None, :] - K[0, 2]) / cam.fx + R_wc[2, 1] * (vs[:, None] - K[1, 2]) / cam.fy
          + R_wc[2, 2])
    dn = np.sqrt(((us[None, :] - K[0, 2]) / cam.fx) ** 2 + ((vs[:, None] - K[1, 2]) / cam.fy) ** 2 + 1.0)
    img = (scene.sky_grey + 30.0 * dz / dn).astype(np.float32)
    zq = np.zeros((hc, wc), np.float32)
    for plane in scene.planes:
        c = plane.corners_world
        if np.dot(plane.normal, C - c[0]) <= 1e-9:
            continue  # seen from behind
        poly = _clip_near((c - C) @ R_wc, NEAR_M)
        if len(poly) < 3:
            continue
        pix = poly @ K.T
        pix = pix[:, :2] / pix[:, 2:3]
        x0, y0 = max(0, math.floor(pix[:, 0].min())), max(0, math.floor(pix[:, 1].min()))
        x1, y1 = min(wc, math.ceil(pix[:, 0].max()) + 1), min(hc, math.ceil(pix[:, 1].max()) + 1)
        if x1 <= x0 or y1 <= y0:
            continue
        h_t, w_t = plane.texture.shape
        eu, ev = R_cw @ (c[1] - c[0]) / w_t, R_cw @ (c[3] - c[0]) / h_t
        M = np.column_stack([eu, ev, R_cw @ (c[0] - C) + 0.5 * (eu + ev)])
        G = np.linalg.inv(K @ M)  # canvas pixel -> (s, t, 1) / depth
        uu = np.arange(x0, x1, dtype=np.float64)[None, :]
        vv = np.arange(y0, y1, dtype=np.float64)[:, None]
        q2 = G[2, 0] * uu + G[2, 1] * vv + G[2, 2]  # = 1 / depth
        s = (G[0, 0] * uu + G[0, 1] * vv + G[0, 2]) / q2
        t = (G[1, 0] * uu + G[1, 1] * vv + G[1, 2]) / q2
        zsub = zq[y0:y1, x0:x1]
        inside = ((q2 > 0) & (q2 < 1.0 / NEAR_M) & (s >= -0.5) & (s <= w_t - 0.5) & (t >= -0.5)
                  & (t <= h_t - 0.5) & (q2 > zsub))
        if not inside.any():
            continue
        s, t, w = s[inside], t[inside], q2[inside]
        # the pixel's footprint in texels: the singular values of d(s, t)/d(u, v)
        ja, jb = (G[0, 0] - s * G[2, 0]) / w, (G[0, 1] - s * G[2, 1]) / w
        jc, jd = (G[1, 0] - t * G[2, 0]) / w, (G[1, 1] - t * G[2, 1]) / w
        S = ja * ja + jb * jb + jc * jc + jd * jd
        det2 = (ja * jd - jb * jc) ** 2
        sigma = np.sqrt(0.5 * (S + np.sqrt(np.maximum(S * S - 4.0 * det2, 0.0))))
        mips = plane.mips
        # isotropic where the surface faces the camera; on an oblique one up to 2 texels of the level per pixel
        # along the foreshortened axis (the pyramid's Gaussian keeps that from aliasing) rather than a level
        # that blurs the other axis by the full foreshortening
        sigma = np.maximum(np.sqrt(det2) / np.maximum(sigma, 1e-12), 0.5 * sigma)
        lev = np.clip(np.log2(np.maximum(sigma, 1e-12)), 0.0, len(mips) - 1.0)
        l0 = np.floor(lev).astype(np.int64)
        frac = (lev - l0).astype(np.float32)
        val = np.zeros(len(s), np.float32)
        for L in range(int(l0.min()), min(int(l0.max()) + 2, len(mips))):
            below, above = l0 == L, (l0 == L - 1) & (frac > 0)
            need = below | above
            if not need.any():
                continue
            scale = 0.5 ** L
            sample = _sample(mips[L], s[need] * scale, t[need] * scale)
            val[need] += np.where(below[need], 1.0 - frac[need], frac[need]) * sample
        img[y0:y1, x0:x1][inside] = val
        zsub[inside] = w
    return img, zq


def render_view(scene: TexturedScene, i: int, *, noise_sigma: float = 2.0, seed: int = 0) -> np.ndarray:
    """View i's image (H, W) uint8 grey: the planes' textures through the camera's pinhole and distortion, blurred
    by `BLUR_SIGMA_PX` and with Gaussian noise of `noise_sigma` grey levels drawn from (scene seed, i, seed)."""
    view = _view(scene, i)
    if not (noise_sigma >= 0 and math.isfinite(noise_sigma)):
        raise InputError(f"noise_sigma must be a finite number ≥ 0, found {noise_sigma}")
    if seed < 0:
        raise InputError(f"seed must be ≥ 0, found {seed}")
    mx, my, canvas = _distortion_map(view.camera)
    ideal, _ = _render_ideal(scene, view, canvas)
    img = cv2.remap(ideal, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    img = cv2.GaussianBlur(img, (0, 0), BLUR_SIGMA_PX)
    if noise_sigma > 0:
        rng = np.random.default_rng([scene.seed, i, seed])
        img += rng.normal(0.0, noise_sigma, img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------------------------
# Scene construction
# --------------------------------------------------------------------------------------------
@dataclass
class _Surface:
    """A plane to be: its corners and how to texture it (textures are drawn after the cameras are placed)."""

    corners: np.ndarray
    style: str  # a key of textures.SURFACES
    name: str
    texel_m: float
    gain: float = 1.0  # shading baked into the texture


def _rect(top_left: np.ndarray, right: np.ndarray, down: np.ndarray, w_m: float, h_m: float) -> np.ndarray:
    tl = np.asarray(top_left, float)
    r, d = np.asarray(right, float) * w_m, np.asarray(down, float) * h_m
    return np.array([tl, tl + r, tl + r + d, tl + d])


def _vertical(bottom_centre, normal, w_m: float, h_m: float) -> np.ndarray:
    """A vertical rectangle facing horizontal `normal`, standing on `bottom_centre`, read upright from its front."""
    n = np.asarray(normal, float)
    up = np.array([0.0, 0.0, 1.0])
    right = np.cross(up, n)
    tl = np.asarray(bottom_centre, float) - right * w_m / 2 + up * h_m
    return _rect(tl, right, -up, w_m, h_m)


def _horizontal(x0: float, y0: float, x1: float, y1: float, z: float, up: bool) -> np.ndarray:
    """A horizontal rectangle seen from above (`up`) or from below."""
    if up:
        return _rect([x0, y1, z], [1, 0, 0], [0, -1, 0], x1 - x0, y1 - y0)
    return _rect([x0, y0, z], [1, 0, 0], [0, 1, 0], x1 - x0, y1 - y0)


def _box(lo, hi, style: str, name: str, texel_m: float, top: bool = True) -> list[_Surface]:
    """The four sides (outward) and the top of an axis-aligned box."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    cx, cy = (lo[:2] + hi[:2]) / 2
    h = hi[2] - lo[2]
    sides = [((hi[0], cy, lo[2]), (1, 0, 0), hi[1] - lo[1]), ((lo[0], cy, lo[2]), (-1, 0, 0), hi[1] - lo[1]),
             ((cx, hi[1], lo[2]), (0, 1, 0), hi[0] - lo[0]), ((cx, lo[1], lo[2]), (0, -1, 0), hi[0] - lo[0])]
    out = [_Surface(_vertical(p, n, w, h), style, f"{name}.{k}", texel_m) for k, (p, n, w) in enumerate(sides)]
    if top:
        out.append(_Surface(_horizontal(lo[0], lo[1], hi[0], hi[1], hi[2], True), style, f"{name}.top", texel_m))
    return out


def _pose(centre, aim, rng, roll_deg: float = 4.0) -> np.ndarray:
    T = np.eye(4)
    R = look_rotation(np.asarray(aim, float) - np.asarray(centre, float), np.array([0.0, 0.0, -1.0]))
    T[:3, :3] = R @ so3.exp(np.array([0.0, 0.0, math.radians(rng.uniform(-roll_deg, roll_deg))]))
    T[:3, 3] = centre
    return T


def _inside_boxes(p, boxes, margin: float) -> bool:
    return any(np.all(p[:2] > b[0][:2] - margin) and np.all(p[:2] < b[1][:2] + margin) and p[2] < b[1][2] + margin
               for b in boxes)


def _building(rng) -> tuple[list[_Surface], Callable, float]:
    """Two to four blocks of 5-15 m on a ground plane; cameras on a ring around them (most) or close in front of
    a facade (30 %), at eye height or from a window opposite (20 %), aimed at a block."""
    boxes: list[tuple[np.ndarray, np.ndarray]] = []
    n_boxes = int(rng.integers(2, 5))
    for _ in range(200):
        if len(boxes) >= n_boxes:
            break
        size = np.array([rng.uniform(6, 14), rng.uniform(5, 12), rng.uniform(5, 15)])
        c = rng.uniform(-12, 12, 2)
        lo = np.array([c[0] - size[0] / 2, c[1] - size[1] / 2, 0.0])
        hi = np.array([c[0] + size[0] / 2, c[1] + size[1] / 2, size[2]])
        if all(np.any(lo[:2] > b[1][:2] + 3) or np.any(hi[:2] < b[0][:2] - 3) for b in boxes):
            boxes.append((lo, hi))
    lo_all = np.min([b[0] for b in boxes], 0)
    hi_all = np.max([b[1] for b in boxes], 0)
    centre = (lo_all + hi_all) / 2
    radius = float(np.linalg.norm(hi_all[:2] - lo_all[:2]) / 2)
    half = radius + 30.0
    surfaces = [_Surface(_horizontal(centre[0] - half, centre[1] - half, centre[0] + half, centre[1] + half, 0.0,
                                     True), "pavement", "ground", 0.06)]
    for k, (lo, hi) in enumerate(boxes):
        for s in _box(lo, hi, "facade", f"block{k}", 0.015, top=True):
            if s.name.endswith("top"):
                s.style = "pavement"  # a flat roof: gravel, vents, markings
            surfaces.append(s)

    def draw(k: int, n: int) -> np.ndarray:
        for _ in range(100):
            b = boxes[int(rng.integers(len(boxes)))]
            size = b[1] - b[0]
            if rng.random() < 0.3:  # close in front of a facade
                face = int(rng.integers(4))
                nrm = [np.array([1, 0, 0]), np.array([-1, 0, 0]), np.array([0, 1, 0]), np.array([0, -1, 0])][face]
                p = b[0] + size * np.array([rng.uniform(0.2, 0.8), rng.uniform(0.2, 0.8), 0.0])
                p[:2] = np.where(nrm[:2] > 0, b[1][:2], np.where(nrm[:2] < 0, b[0][:2], p[:2]))
                aim = p + np.array([0, 0, rng.uniform(1.5, max(2.0, 0.6 * size[2]))])
                cam = aim + nrm * rng.uniform(4, 10) + np.cross([0, 0, 1], nrm) * rng.uniform(-3, 3)
                cam[2] = rng.uniform(1.4, 3.0)
            else:
                az = 2 * math.pi * (k + rng.uniform(-0.4, 0.4)) / n
                d = radius + rng.uniform(6, 20)
                cam = centre + np.array([d * math.cos(az), d * math.sin(az), 0.0])
                cam[2] = rng.uniform(6, 12) if rng.random() < 0.2 else rng.uniform(1.4, 3.5)
                near = min(boxes, key=lambda bb: np.linalg.norm((bb[0][:2] + bb[1][:2]) / 2 - cam[:2])
                           + rng.uniform(0, 8))
                nsize = near[1] - near[0]
                aim = near[0] + nsize * np.array([rng.uniform(0.2, 0.8), rng.uniform(0.2, 0.8),
                                                  rng.uniform(0.15, 0.7)])
            if not _inside_boxes(cam, boxes, 1.0):
                return _pose(cam, aim, rng)
        raise AssertionError("no camera position outside the blocks")  # pragma: no cover

    return surfaces, draw, 200.0


def _room(rng) -> tuple[list[_Surface], Callable, float]:
    """A 10-16 × 7-10 × 2.8-3.5 m hall: four walls, floor, ceiling and five to nine furniture boxes; cameras along
    the walls (0.3 m in), 1.2-2.8 m up, each aimed at another wall (half) or at the floor 2-6 m away (half), so a
    camera sees a part of the room, not all of it."""
    W, D, H = rng.uniform(10, 16), rng.uniform(7, 10), rng.uniform(2.8, 3.5)
    walls = [((W / 2, 0, 0), (0, 1, 0), W), ((W / 2, D, 0), (0, -1, 0), W), ((0, D / 2, 0), (1, 0, 0), D),
             ((W, D / 2, 0), (-1, 0, 0), D)]
    surfaces = [
        _Surface(_horizontal(0, 0, W, D, 0.0, True), "floor", "floor", 0.008, rng.uniform(0.8, 1.0)),
        _Surface(_horizontal(0, 0, W, D, H, False), "ceiling", "ceiling", 0.015, rng.uniform(0.9, 1.0)),
    ]
    for name, (p, n, w) in zip(("south", "north", "west", "east"), walls, strict=True):
        surfaces.append(_Surface(_vertical(p, n, w, H), "wall", f"wall.{name}", 0.006, rng.uniform(0.8, 1.0)))
    boxes: list[tuple[np.ndarray, np.ndarray]] = []
    n_boxes = int(rng.integers(5, 10))
    for _ in range(300):
        if len(boxes) >= n_boxes:
            break
        size = np.array([rng.uniform(0.6, 2.4), rng.uniform(0.4, 1.2), rng.uniform(0.4, 2.0)])
        if rng.random() < 0.5:
            size[:2] = size[1::-1]
        c = np.array([rng.uniform(1.2, W - 1.2), rng.uniform(1.2, D - 1.2)])
        lo = np.array([c[0] - size[0] / 2, c[1] - size[1] / 2, 0.0])
        hi = np.array([c[0] + size[0] / 2, c[1] + size[1] / 2, size[2]])
        if all(np.any(lo[:2] > b[1][:2] + 0.6) or np.any(hi[:2] < b[0][:2] - 0.6) for b in boxes):
            boxes.append((lo, hi))
    for k, (lo, hi) in enumerate(boxes):
        surfaces += _box(lo, hi, "furniture", f"box{k}", 0.005)
    inset = 0.3
    perim = 2 * (W + D)

    def draw(k: int, n: int) -> np.ndarray:
        s = ((k + rng.uniform(-0.4, 0.4)) / n) % 1.0 * perim
        if s < W:
            c, own = [s, inset], 0
        elif s < W + D:
            c, own = [W - inset, s - W], 3
        elif s < 2 * W + D:
            c, own = [W - (s - W - D), D - inset], 1
        else:
            c, own = [inset, D - (s - 2 * W - D)], 2
        cam = np.array([np.clip(c[0], inset, W - inset), np.clip(c[1], inset, D - inset), rng.uniform(1.2, 2.8)])
        inward = np.array(walls[own][1], float)
        if rng.random() < 0.5:  # a point on another wall
            p, n_w, w = walls[int(rng.choice([j for j in range(4) if j != own]))]
            along = np.cross([0, 0, 1], n_w)
            aim = np.array(p, float) + along * rng.uniform(-0.45, 0.45) * w + np.array([0, 0, rng.uniform(0.5, 2.2)])
        else:  # the floor 2-6 m away, into the room
            ang = rng.uniform(-1.1, 1.1)
            d = np.array([inward[0] * math.cos(ang) - inward[1] * math.sin(ang),
                          inward[0] * math.sin(ang) + inward[1] * math.cos(ang), 0.0])
            aim = cam + d * rng.uniform(2.0, 6.0)
            aim[:2] = np.clip(aim[:2], 0.3, [W - 0.3, D - 0.3])
            aim[2] = 0.0
        return _pose(cam, aim, rng)

    return surfaces, draw, 160.0


def _courtyard(rng) -> tuple[list[_Surface], Callable, float]:
    """An open square of 26-40 × 20-30 m closed by two or three facades a side (8-16 m high, set back 0-1.2 m,
    joined by short return walls), a paved ground and one to three kiosks; half the cameras in the square looking
    at a facade, half at its edge looking across."""
    Sx, Sy = rng.uniform(26, 40), rng.uniform(20, 30)
    surfaces = [_Surface(_horizontal(-25, -25, Sx + 25, Sy + 25, 0.0, True), "pavement", "ground", 0.06)]
    facades = []  # (bottom centre, inward normal, width, height)
    sides = [((0, 0), (1, 0), (0, 1), Sx), ((Sx, Sy), (-1, 0), (0, -1), Sx),
             ((Sx, 0), (0, 1), (-1, 0), Sy), ((0, Sy), (0, -1), (1, 0), Sy)]
    for side, (start, along, inward, length) in enumerate(sides):
        start, along, inward = (np.array([*v, 0.0], float) for v in (start, along, inward))
        cuts = np.sort(rng.uniform(0.25, 0.75, int(rng.integers(1, 3)))) * length
        edges = np.concatenate([[0.0], cuts, [length]])
        setbacks = rng.uniform(0.0, 1.2, len(edges) - 1)
        heights = rng.uniform(8, 16, len(edges) - 1)
        for k in range(len(edges) - 1):
            w = edges[k + 1] - edges[k]
            p = start + along * (edges[k] + w / 2) - inward * setbacks[k]
            facades.append((p, inward, w, heights[k]))
            surfaces.append(_Surface(_vertical(p, inward, w, heights[k]), "facade", f"side{side}.{k}", 0.015))
            if k > 0 and abs(setbacks[k] - setbacks[k - 1]) > 0.05:  # the return wall between two setbacks
                q = start + along * edges[k] - inward * (setbacks[k] + setbacks[k - 1]) / 2
                nrm = along if setbacks[k] > setbacks[k - 1] else -along
                surfaces.append(_Surface(_vertical(q, nrm, abs(setbacks[k] - setbacks[k - 1]),
                                                   min(heights[k], heights[k - 1])), "facade",
                                         f"side{side}.{k}.return", 0.015))
    boxes: list[tuple[np.ndarray, np.ndarray]] = []
    n_boxes = int(rng.integers(1, 4))
    for _ in range(100):
        if len(boxes) >= n_boxes:
            break
        size = np.array([rng.uniform(1.5, 4), rng.uniform(1.5, 3), rng.uniform(2, 3.5)])
        c = np.array([rng.uniform(0.3, 0.7) * Sx, rng.uniform(0.3, 0.7) * Sy])
        lo, hi = np.array([*(c - size[:2] / 2), 0.0]), np.array([*(c + size[:2] / 2), size[2]])
        if all(np.any(lo[:2] > b[1][:2] + 2) or np.any(hi[:2] < b[0][:2] - 2) for b in boxes):
            boxes.append((lo, hi))
    for k, (lo, hi) in enumerate(boxes):
        surfaces += _box(lo, hi, "furniture", f"kiosk{k}", 0.008)

    def facade_point(f) -> np.ndarray:
        p, inward, w, h = f
        along = np.cross([0, 0, 1], inward)
        return p + along * rng.uniform(-0.4, 0.4) * w + np.array([0, 0, rng.uniform(2.0, 0.6 * h)])

    def draw(k: int, n: int) -> np.ndarray:
        for _ in range(100):
            if k % 2 == 0:  # in the square, looking at a facade
                cam = np.array([rng.uniform(0.15, 0.85) * Sx, rng.uniform(0.15, 0.85) * Sy, rng.uniform(1.5, 3.0)])
                aim = facade_point(facades[int(rng.integers(len(facades)))])
            else:  # at the edge, in front of a facade, looking across
                f = facades[int(rng.integers(len(facades)))]
                along = np.cross([0, 0, 1], f[1])
                cam = f[0] + f[1] * rng.uniform(1.0, 3.0) + along * rng.uniform(-0.4, 0.4) * f[2]
                cam[2] = rng.uniform(1.5, 3.5)
                others = [g for g in facades if np.dot(g[1], f[1]) < 0.5]
                aim = facade_point(others[int(rng.integers(len(others)))])
            if not _inside_boxes(cam, boxes, 0.5):
                return _pose(cam, aim, rng)
        raise AssertionError("no camera position outside the kiosks")  # pragma: no cover

    return surfaces, draw, 200.0


_LAYOUTS = {"building": _building, "room": _room, "courtyard": _courtyard}


def _draw_camera(rng, width: int, height: int) -> PinholeCamera:
    f = F_OVER_WIDTH * width * rng.uniform(1 - F_SPREAD, 1 + F_SPREAD)
    j = PRINCIPAL_JITTER_PX
    return PinholeCamera(width, height, f, f, (width - 1) / 2 + rng.uniform(-j, j),
                         (height - 1) / 2 + rng.uniform(-j, j),
                         (float(rng.uniform(*K1_RANGE)), float(rng.uniform(*K2_RANGE)), 0.0, 0.0, 0.0))


def _components(n: int, edges: set[tuple[int, int]]) -> list[set[int]]:
    parent = list(range(n))

    def root(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b in edges:
        parent[root(a)] = root(b)
    comps: dict[int, set[int]] = {}
    for a in range(n):
        comps.setdefault(root(a), set()).add(a)
    return sorted(comps.values(), key=lambda s: (-len(s), min(s)))


def make_scene(kind: str, n_views: int, seed: int, *, width: int = 640, height: int = 480) -> TexturedScene:
    """A textured scene of `kind` ("building", "room", "courtyard") with `n_views` cameras of `width` × `height`
    pixels, deterministic by seed (docs/scenes.md).

    Cameras are drawn by the kind's layout; then, up to 50 times, the views outside the largest component of the
    true vision graph are drawn again, so the graph is connected whenever the layout allows it (a scene of a few
    views may stay disconnected). Each plane's texture has its own generator and is drawn on first use (rendering),
    so the geometry and the vision graph come fast and moving a camera never changes a texture. Random streams:
    default_rng([seed, kind, 0]) geometry and cameras, [seed, kind, 1, plane] the textures.
    """
    if kind not in _LAYOUTS:
        raise InputError(f"unknown scene kind {kind!r}; expected one of {', '.join(KINDS)}")
    if isinstance(n_views, bool) or not isinstance(n_views, int) or n_views < 2:
        raise InputError(f"a scene needs at least 2 views, found {n_views!r}")
    if width < 32 or height < 32:
        raise InputError(f"images must be at least 32×32 pixels, found {width}×{height}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"seed must be an integer ≥ 0, found {seed!r}")
    code = _KIND_CODE[kind]
    rng = np.random.default_rng([seed, code, 0])
    surfaces, draw, sky = _LAYOUTS[kind](rng)
    if kind != "room":  # sunlight: facades facing the sun brighter, baked into the textures
        az = rng.uniform(0, 2 * math.pi)
        sun = np.array([0.6 * math.cos(az), 0.6 * math.sin(az), 0.8])
        for s in surfaces:
            n = np.cross(s.corners[3] - s.corners[0], s.corners[1] - s.corners[0])
            s.gain = 0.6 + 0.4 * max(0.0, float(np.dot(n / np.linalg.norm(n), sun)))
    cams = [_draw_camera(rng, width, height) for _ in range(n_views)]
    poses = [draw(k, n_views) for k in range(n_views)]
    planes = []
    for p, s in enumerate(surfaces):
        w_m = float(np.linalg.norm(s.corners[1] - s.corners[0]))
        h_m = float(np.linalg.norm(s.corners[3] - s.corners[0]))
        texel = max(s.texel_m, max(w_m, h_m) / textures.MAX_TEXTURE_PX)
        planes.append(TexturedPlane(s.corners, partial(_draw_texture, s.style, [seed, code, 1, p], w_m, h_m, texel,
                                                       s.gain), s.name))

    def scene_of() -> TexturedScene:
        return TexturedScene(kind, seed, [SceneView(str(k), cams[k], poses[k]) for k in range(n_views)], planes, sky)

    scene = scene_of()
    overlap = view_overlap(scene)
    for _ in range(_CONNECT_ROUNDS):
        comps = _components(n_views, _edges(overlap, MIN_OVERLAP))
        if len(comps) == 1:
            break
        redraw = sorted(set().union(*comps[1:]))
        for k in redraw:
            poses[k] = draw(k, n_views)
        scene = scene_of()
        # only the redrawn views' rows and columns change
        overlap = overlap.copy()
        overlap[redraw, :] = view_overlap(scene, rows=redraw)[redraw, :]
        overlap[:, redraw] = view_overlap(scene, cols=redraw)[:, redraw]
        scene._overlap[(OVERLAP_GRID, True)] = overlap.copy()
    return scene


def _draw_texture(style: str, seed: list[int], w_m: float, h_m: float, texel_m: float, gain: float) -> np.ndarray:
    tex = textures.SURFACES[style](np.random.default_rng(seed), w_m, h_m, texel_m)
    if gain != 1.0:
        tex = np.clip(np.rint(tex.astype(np.float32) * gain), 0, 255).astype(np.uint8)
    return tex


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------
def image_name(i: int, n_views: int) -> str:
    """The file name of view i's image: view_00.png … (zero-padded to the width of the largest index)."""
    return f"view_{i:0{max(2, len(str(n_views - 1)))}d}.png"


def write_scene(scene: TexturedScene, out_dir: str | Path, *, noise_sigma: float = 2.0, seed: int = 0) -> list[Path]:
    """Write the scene as camnet's files (docs/scenes.md): every view's image (`image_name`), `intrinsics.json`
    (docs/formats.md) and `ground_truth.json` (the camnet.ground_truth/1 poses that `camnet calibrate score` reads,
    plus the true vision graph and the planes). Camera ids are the views' names. Returns the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n = len(scene.views)
    names = [v.name for v in scene.views]
    if len(set(names)) != n:
        raise InputError(f"view names must be unique camera ids, found {names}")
    paths = []
    for i in range(n):
        p = out / image_name(i, n)
        if not cv2.imwrite(str(p), render_view(scene, i, noise_sigma=noise_sigma, seed=seed)):
            raise InputError("could not write the image", where=str(p))
        paths.append(p)
    write_intrinsics(out / "intrinsics.json", {v.name: v.camera for v in scene.views})
    paths.append(out / "intrinsics.json")
    overlap = view_overlap(scene)
    edges = sorted(true_vision_graph(scene))
    cams = {v.name: {"R_world_camera": v.T_world_cam[:3, :3].tolist(), "t_world_camera": v.T_world_cam[:3, 3].tolist(),
                     "image": image_name(i, n)} for i, v in enumerate(scene.views)}
    data = {
        "format": GROUND_TRUTH_FORMAT,
        "frame": "scene world (metres, z up); camnet scores in the reference camera's frame",
        "reference_camera": sorted_ids(names)[0],
        "scenario": {"family": "textured", "kind": scene.kind, "seed": scene.seed, "views": n,
                     "noise_sigma": noise_sigma, "render_seed": seed, "blur_sigma_px": BLUR_SIGMA_PX},
        "cameras": {cid: cams[cid] for cid in sorted_ids(names)},
        "vision_graph": {
            "rule": "edge when min(O[i,j], O[j,i]) >= min_overlap; O[i,j] = share of view i's ray grid whose surface "
                    "view j images alike (visible; the local affine map between the two images of the surface "
                    "with a transition tilt <= max_tilt and a scale change within max_scale_ratio; incidence "
                    "within max_incidence_deg in both)",
            "min_overlap": MIN_OVERLAP, "grid": list(OVERLAP_GRID), "max_tilt": MAX_TILT,
            "max_incidence_deg": MAX_INCIDENCE_DEG, "max_scale_ratio": MAX_SCALE_RATIO,
            "edges": [[names[a], names[b]] for a, b in edges],
            "overlap": {"cameras": names, "O": np.round(overlap, 4).tolist()},
        },
        "planes": [{"name": p.name, "corners_world": p.corners_world.tolist()} for p in scene.planes],
    }
    atomic_write_json(out / "ground_truth.json", data)
    paths.append(out / "ground_truth.json")
    return paths


def graph_summary(n_views: int, edges: set[tuple[int, int]]) -> str:
    """'24 nodes, 38 edges (14 % of pairs), degree 1-8, connected' (or 'k components')."""
    deg = np.zeros(n_views, int)
    for a, b in edges:
        deg[a] += 1
        deg[b] += 1
    pairs = n_views * (n_views - 1) // 2
    k = len(_components(n_views, edges))
    return (f"{n_views} nodes, {len(edges)} edges ({100 * len(edges) / max(pairs, 1):.0f} % of pairs), degree "
            f"{deg.min()}-{deg.max()}, {'connected' if k == 1 else f'{k} components'}")


__all__ = ["KINDS", "MIN_OVERLAP", "SceneView", "TexturedPlane", "TexturedScene", "backproject", "graph_summary",
           "image_name", "make_scene", "project", "render_view", "surface_points", "true_vision_graph", "view_overlap",
           "visible", "write_scene"]
