"""Synthetic image pairs with known correspondence for the digest and matching tests (and tests/bench/bench_digest.py).

A dead-leaves texture (random overlapping polygons and ellipses, radii from a power law, plus fine noise) is
non-repeating at every scale, so SIFT finds thousands of distinctive features. A scene is a convex "building
corner": two textured faces z = z0 + slope·|x| meeting along the vertical line x = 0, seen by two pinhole
cameras at known poses; each face's image is a homography of its texture, so every pixel's true correspondence
in the other view is exact. Two planes, not one, so the fundamental matrix is well defined (a single plane leaves
a family of them).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

WIDTH_PX, HEIGHT_PX = 640, 480
F_PX = 500.0
TEX_M_PER_PX = 0.008  # ≈ the image's footprint at 4 m, so warping neither aliases nor blurs much


def dead_leaves(h: int, w: int, seed: int) -> np.ndarray:
    """(h, w) uint8 texture, deterministic by seed."""
    rng = np.random.default_rng(seed)
    img = np.full((h, w), 128, np.uint8)
    for _ in range(int(h * w / 400)):
        r = 4 + 60 * rng.random() ** 3
        cx, cy = rng.uniform(-r, w + r), rng.uniform(-r, h + r)
        g = int(rng.integers(0, 256))
        if rng.random() < 0.5:
            k = int(rng.integers(3, 7))
            a = np.sort(rng.uniform(0, 2 * np.pi, k))
            rr = r * rng.uniform(0.4, 1.0, k)
            pts = np.stack([cx + rr * np.cos(a), cy + rr * np.sin(a)], 1)
            cv2.fillPoly(img, [np.round(pts * 16).astype(np.int32)], g, cv2.LINE_AA, 4)
        else:
            axes = (round(r * 16), round(r * rng.uniform(0.3, 1) * 16))
            cv2.ellipse(img, (round(cx * 16), round(cy * 16)), axes, float(rng.uniform(0, 180)), 0, 360, g, -1,
                        cv2.LINE_AA, 4)
    noise = cv2.resize(rng.standard_normal((h // 4 + 1, w // 4 + 1)).astype(np.float32), (w, h),
                       interpolation=cv2.INTER_CUBIC)
    return np.clip(img.astype(np.float32) + 12 * noise, 0, 255).astype(np.uint8)


def look_at(C: np.ndarray, target: np.ndarray, roll_rad: float = 0.0) -> np.ndarray:
    """R_cam_world of a camera at C looking at target (OpenCV axes, y down), rolled about its axis."""
    z = target - C
    z = z / np.linalg.norm(z)
    x = np.cross(np.array([0.0, 1.0, 0.0]), z)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    c, s = np.cos(roll_rad), np.sin(roll_rad)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ R


@dataclass(frozen=True)
class Face:
    origin: np.ndarray  # world point of texture pixel (0, 0)
    u: np.ndarray  # world step per texture column
    v: np.ndarray  # world step per texture row
    texture: np.ndarray


@dataclass(frozen=True)
class View:
    K: np.ndarray
    R_cam_world: np.ndarray
    C_world: np.ndarray

    def H_img_tex(self, face: Face) -> np.ndarray:
        t = -self.R_cam_world @ self.C_world
        return self.K @ np.column_stack([self.R_cam_world @ face.u, self.R_cam_world @ face.v,
                                         self.R_cam_world @ face.origin + t])


def corner_faces(seed: int, z0_m: float = 4.0, slope: float = 0.7, half_width_m: float = 3.0,
                 height_m: float = 4.0) -> list[Face]:
    """The two faces of the corner, each with its own texture (seeds seed, seed + 1)."""
    faces = []
    tw = int(round(half_width_m * np.hypot(1, slope) / TEX_M_PER_PX))
    th = int(round(height_m / TEX_M_PER_PX))
    for k, sign in enumerate((-1.0, 1.0)):
        edge = np.array([0.0, -height_m / 2, z0_m])
        dirn = np.array([sign, 0.0, slope]) / np.hypot(1, slope)
        faces.append(Face(edge, dirn * TEX_M_PER_PX, np.array([0.0, TEX_M_PER_PX, 0.0]),
                          dead_leaves(th, tw, seed + k)))
    return faces


def views(baseline_m: float = 1.0) -> tuple[View, View]:
    K = np.array([[F_PX, 0, (WIDTH_PX - 1) / 2], [0, F_PX, (HEIGHT_PX - 1) / 2], [0, 0, 1]])
    target = np.array([0.0, 0.0, 4.0])
    C0 = np.array([-baseline_m / 2, -0.1, 0.0])
    C1 = np.array([baseline_m / 2, 0.15, 0.3])
    return View(K, look_at(C0, target, 0.0), C0), View(K, look_at(C1, target, 0.08), C1)


def render(view: View, faces: list[Face], noise_sigma: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(grey image uint8, face label per pixel: -1 background, else the face's index)."""
    img = np.zeros((HEIGHT_PX, WIDTH_PX), np.float32)
    label = np.full((HEIGHT_PX, WIDTH_PX), -1, np.int8)
    for k, f in enumerate(faces):
        H = view.H_img_tex(f)
        warped = cv2.warpPerspective(f.texture.astype(np.float32), H, (WIDTH_PX, HEIGHT_PX), flags=cv2.INTER_LINEAR)
        mask = cv2.warpPerspective(np.ones(f.texture.shape, np.float32), H, (WIDTH_PX, HEIGHT_PX),
                                   flags=cv2.INTER_LINEAR) > 0.999
        img[mask] = warped[mask]
        label[mask] = k
    rng = np.random.default_rng(seed)
    img += rng.normal(0.0, noise_sigma, img.shape).astype(np.float32)
    return np.clip(np.round(img), 0, 255).astype(np.uint8), label


@dataclass(frozen=True)
class Pair:
    image0: np.ndarray
    image1: np.ndarray
    label0: np.ndarray
    H10: list[np.ndarray | None]  # per face: image-0 pixel -> image-1 pixel (None for an unrelated pair)

    def true_xy1(self, xy0: np.ndarray) -> np.ndarray:
        """Image-1 position of each image-0 pixel's surface point (NaN on background)."""
        out = np.full((len(xy0), 2), np.nan)
        lab = self.label0[np.clip(np.round(xy0[:, 1]).astype(int), 0, HEIGHT_PX - 1),
                          np.clip(np.round(xy0[:, 0]).astype(int), 0, WIDTH_PX - 1)]
        for k, H in enumerate(self.H10):
            sel = lab == k
            if H is None or not sel.any():
                continue
            p = np.column_stack([xy0[sel], np.ones(sel.sum())]) @ H.T
            out[sel] = p[:, :2] / p[:, 2:]
        return out


def corner_pair(seed: int, *, noise_sigma: float = 2.0, related: bool = True, baseline_m: float = 1.0) -> Pair:
    """Two views of one corner (related) or of two corners with independent textures (unrelated)."""
    v0, v1 = views(baseline_m)
    faces0 = corner_faces(seed)
    faces1 = faces0 if related else corner_faces(seed + 1000)
    im0, lab0 = render(v0, faces0, noise_sigma, seed)
    im1, _ = render(v1, faces1, noise_sigma, seed + 1)
    H10 = [v1.H_img_tex(f) @ np.linalg.inv(v0.H_img_tex(f)) if related else None for f in faces0]
    return Pair(im0, im1, lab0, H10)
