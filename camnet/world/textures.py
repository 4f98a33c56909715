"""Procedural grey textures for the textured test world (camnet/world/textured.py), deterministic by generator.

Every texture is a surface the size of a real one (`w_m` × `h_m` at `texel_m` metres per texel) made of layers
whose sizes are given in metres, so a wall, a facade and a floor look right beside each other at any texel size:

* multi-scale value noise (cubic-upsampled Gaussian grids from metres down to two texels) for grain and stains;
* a material with random variation per element: bricks, panels, slabs, tiles or planks, each element its own
  tone and noise, rows offset by random amounts, so no two neighbourhoods are alike;
* structure: windows, doors, posters, pictures, shelves, whiteboards, markings, each drawn with its own random
  size, frame, contents and glyphs;
* scattered shapes (circles, rings, ellipses, polygons, strokes) and rotated glyph strings (OpenCV's Hershey fonts)
  at many sizes, the distinctive corners and blobs SIFT finds and matches across views.

Exactly repeating patterns are avoided on purpose: a grid of identical windows or bricks makes feature matching
ambiguous, and a vision-graph test on such a scene would measure the pattern, not the matcher. Element grids
(bricks, slabs) are kept at low contrast and broken by per-element tone, noise and overlays.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

_FONTS = (cv2.FONT_HERSHEY_SIMPLEX, cv2.FONT_HERSHEY_DUPLEX, cv2.FONT_HERSHEY_COMPLEX, cv2.FONT_HERSHEY_TRIPLEX,
          cv2.FONT_HERSHEY_COMPLEX_SMALL, cv2.FONT_HERSHEY_SCRIPT_SIMPLEX, cv2.FONT_HERSHEY_PLAIN)
_GLYPHS = "ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789#&%@?+=<>*$"
MAX_TEXTURE_PX = 2048  # longest texture side; a larger surface gets coarser texels (textured.py)


class _Canvas:
    """A float32 texture being drawn, with metre-to-texel conversion."""

    def __init__(self, rng: np.random.Generator, w_m: float, h_m: float, texel_m: float) -> None:
        self.rng = rng
        self.texel_m = texel_m
        self.w = max(8, round(w_m / texel_m))
        self.h = max(8, round(h_m / texel_m))
        self.img = np.zeros((self.h, self.w), np.float32)

    def px(self, m: float) -> float:
        return m / self.texel_m

    def uint8(self) -> np.ndarray:
        return np.clip(np.rint(self.img), 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------------------------
# Layers
# --------------------------------------------------------------------------------------------
def _noise(rng: np.random.Generator, h: int, w: int, cell_px: float, aspect: float = 1.0) -> np.ndarray:
    """Zero-mean, unit-scale smooth noise with features `cell_px` texels across (× `aspect` along x)."""
    cx = max(1.0, cell_px * aspect)
    cy = max(1.0, cell_px)
    gw, gh = int(math.ceil(w / cx)) + 4, int(math.ceil(h / cy)) + 4
    grid = rng.standard_normal((gh, gw)).astype(np.float32)
    up = cv2.resize(grid, (round(gw * cx), round(gh * cy)), interpolation=cv2.INTER_CUBIC)
    ox, oy = round(2 * cx), round(2 * cy)
    return up[oy:oy + h, ox:ox + w]


def add_noise(c: _Canvas, scales_m: list[tuple[float, float]], aspect: float = 1.0) -> None:
    """Add octaves of noise: (feature size in metres, amplitude in grey levels); sizes below 2 texels are skipped
    (they would alias at the texture's own resolution)."""
    coarse = None
    ch, cw = -(-c.h // 4), -(-c.w // 4)
    for size_m, amp in scales_m:
        cell = c.px(size_m)
        if cell >= 8.0 * max(1.0, 1.0 / aspect):  # drawn at a quarter of the resolution, upsampled once
            if coarse is None:
                coarse = np.zeros((ch, cw), np.float32)
            coarse += amp * _noise(c.rng, ch, cw, cell / 4, aspect)
        elif cell >= 2.0:
            c.img += amp * _noise(c.rng, c.h, c.w, cell, aspect)
    if coarse is not None:
        c.img += cv2.resize(coarse, (cw * 4, ch * 4), interpolation=cv2.INTER_CUBIC)[:c.h, :c.w]
    c.img += scales_m[-1][1] * 0.5 * c.rng.standard_normal((c.h, c.w)).astype(np.float32)  # texel grain


def _elements(c: _Canvas, el_w_m: float, el_h_m: float, gap_m: float, tone_sd: float, gap_tone: float,
              stagger: bool, region: tuple[int, int, int, int] | None = None) -> None:
    """A running-bond grid (bricks, slabs, tiles, planks) over `region` (x0, y0, x1, y1): each element its own tone,
    rows offset by a random fraction (half an element when `stagger`, plus jitter), lengths varying ±15 %."""
    rng = c.rng
    x0, y0, x1, y1 = region or (0, 0, c.w, c.h)
    eh = max(2.0, c.px(el_h_m))
    ew = max(2.0, c.px(el_w_m))
    gap = max(1.0, c.px(gap_m))
    ys = np.arange(y1 - y0, dtype=np.float32)
    xs = np.arange(x1 - x0, dtype=np.float32)
    row = (ys // eh).astype(np.int32)  # every texel row belongs to one element row
    n_rows = int(row[-1]) + 1
    offs = (0.5 * (np.arange(n_rows) % 2) if stagger else np.zeros(n_rows)) + rng.uniform(-0.15, 0.15, n_rows)
    # per-row element length jitter keeps columns from lining up into one long repeating grid
    row_w = (ew * rng.uniform(0.85, 1.15, n_rows)).astype(np.float32)
    xr = xs[None, :] / row_w[row][:, None] + offs[row].astype(np.float32)[:, None]
    col = np.floor(xr)
    fx = (xr - col) * row_w[row][:, None]
    col = col.astype(np.int32) + 1  # offsets lie in (-0.15, 0.65): columns from -1
    tone = rng.normal(0.0, tone_sd, (n_rows, int(col.max()) + 1)).astype(np.float32)
    val = tone[row[:, None], col]
    fy = (ys - row * eh)[:, None]
    val[(fx < gap) | (fy < gap)] = gap_tone
    c.img[y0:y1, x0:x1] += val


def _spot(rng: np.random.Generator, lo: float, hi: float) -> float:
    """Uniform in [lo, hi], or lo when the item does not fit (a surface narrower than it)."""
    return float(rng.uniform(lo, max(lo, hi)))


def _rotated_rect(center, size, angle_deg) -> np.ndarray:
    return cv2.boxPoints((tuple(map(float, center)), tuple(map(float, size)), float(angle_deg))).astype(np.int32)


def add_shapes(c: _Canvas, count: int, size_m: tuple[float, float], region=None, contrast: float = 90.0) -> None:
    """Scatter `count` shapes of log-uniform size (metres) over `region` (x0, y0, x1, y1), each a random grey
    relative to the mean, some filled, some outlined."""
    rng = c.rng
    x0, y0, x1, y1 = region or (0, 0, c.w, c.h)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return
    base = float(c.img[y0:y1, x0:x1].mean())
    lo, hi = math.log(c.px(size_m[0])), math.log(c.px(size_m[1]))
    for _ in range(count):
        s = math.exp(rng.uniform(lo, hi))
        if s < 2.0:
            continue
        p = (int(rng.uniform(x0, x1)), int(rng.uniform(y0, y1)))
        v = float(np.clip(base + rng.uniform(-contrast, contrast), 0, 255))
        th = -1 if rng.random() < 0.6 else max(1, int(s * rng.uniform(0.05, 0.2)))
        kind = int(rng.integers(6))
        if kind == 0:
            cv2.circle(c.img, p, max(1, int(s / 2)), v, th, cv2.LINE_AA)
        elif kind == 1:
            cv2.ellipse(c.img, p, (max(1, int(s / 2)), max(1, int(s * rng.uniform(0.15, 0.5)))),
                        rng.uniform(0, 180), 0, rng.choice([360, rng.uniform(90, 300)]), v, th, cv2.LINE_AA)
        elif kind == 2:
            cv2.drawContours(c.img, [_rotated_rect(p, (s, s * rng.uniform(0.2, 1.0)), rng.uniform(0, 180))], 0, v,
                             th, cv2.LINE_AA)
        elif kind == 3:
            n = int(rng.integers(3, 8))
            ang = np.sort(rng.uniform(0, 2 * math.pi, n))
            r = s / 2 * rng.uniform(0.4, 1.0, n)
            pts = np.stack([p[0] + r * np.cos(ang), p[1] + r * np.sin(ang)], 1).astype(np.int32)
            if th < 0:
                cv2.fillPoly(c.img, [pts], v, cv2.LINE_AA)
            else:
                cv2.polylines(c.img, [pts], True, v, th, cv2.LINE_AA)
        elif kind == 4:
            n = int(rng.integers(2, 6))
            pts = (np.array(p) + np.cumsum(rng.normal(0, s / 2, (n, 2)), 0)).astype(np.int32)
            cv2.polylines(c.img, [pts], False, v, max(1, int(s * rng.uniform(0.04, 0.15))), cv2.LINE_AA)
        else:
            cv2.circle(c.img, p, max(1, int(s / 2)), v, max(1, int(s / 8)), cv2.LINE_AA)
            cv2.circle(c.img, p, max(1, int(s / 6)), float(np.clip(255 - v, 0, 255)), -1, cv2.LINE_AA)


def add_glyphs(c: _Canvas, count: int, height_m: tuple[float, float], region=None, rotate_deg: float = 30.0,
               contrast: float = 100.0) -> None:
    """Scatter `count` random strings (1-6 characters, random font, weight and rotation) over `region`."""
    rng = c.rng
    x0, y0, x1, y1 = region or (0, 0, c.w, c.h)
    if x1 - x0 < 4 or y1 - y0 < 4:
        return
    for _ in range(count):
        hpx = math.exp(rng.uniform(math.log(c.px(height_m[0])), math.log(c.px(height_m[1]))))
        if hpx < 5:
            continue
        text = "".join(rng.choice(list(_GLYPHS), int(rng.integers(1, 7))))
        font = int(rng.choice(_FONTS)) | (cv2.FONT_ITALIC if rng.random() < 0.2 else 0)
        scale = hpx / 22.0
        thick = max(1, int(hpx * rng.uniform(0.05, 0.15)))
        (tw, th), base = cv2.getTextSize(text, font, scale, thick)
        pad = thick + 2
        patch = np.zeros((th + base + 2 * pad, tw + 2 * pad), np.uint8)  # putText draws on 8-bit images only
        cv2.putText(patch, text, (pad, th + pad), font, scale, 255, thick, cv2.LINE_AA)
        patch = patch.astype(np.float32) / 255.0
        ang = rng.uniform(-rotate_deg, rotate_deg)
        d = int(math.hypot(*patch.shape)) + 2
        M = cv2.getRotationMatrix2D((patch.shape[1] / 2, patch.shape[0] / 2), ang, 1.0)
        M[:, 2] += (d - patch.shape[1]) / 2, (d - patch.shape[0]) / 2
        mask = cv2.warpAffine(patch, M, (d, d))
        px, py = int(rng.uniform(x0, x1)) - d // 2, int(rng.uniform(y0, y1)) - d // 2
        ax0, ay0, ax1, ay1 = max(px, 0), max(py, 0), min(px + d, c.w), min(py + d, c.h)
        if ax1 <= ax0 or ay1 <= ay0:
            continue
        m = mask[ay0 - py:ay1 - py, ax0 - px:ax1 - px]
        sub = c.img[ay0:ay1, ax0:ax1]
        bg = float(sub.mean())
        v = bg + contrast * (1 if bg < 128 else -1) * rng.uniform(0.6, 1.0)
        sub[:] = sub * (1 - m) + v * m


def _fill_rect(c: _Canvas, x0, y0, x1, y1, value: float, noise_amp: float = 0.0) -> tuple[int, int, int, int]:
    x0, y0 = max(0, int(x0)), max(0, int(y0))
    x1, y1 = min(c.w, int(x1)), min(c.h, int(y1))
    if x1 > x0 and y1 > y0:
        c.img[y0:y1, x0:x1] = value
        if noise_amp > 0:
            c.img[y0:y1, x0:x1] += noise_amp * _noise(c.rng, y1 - y0, x1 - x0, max(2.0, (x1 - x0) / 6))
    return x0, y0, x1, y1


def _picture(c: _Canvas, x0, y0, x1, y1) -> None:
    """A poster, picture or sign: frame, its own background and random content (shapes, glyphs, noise)."""
    rng = c.rng
    frame = max(1, int(min(x1 - x0, y1 - y0) * rng.uniform(0.0, 0.08)))
    _fill_rect(c, x0, y0, x1, y1, rng.uniform(10, 245))
    r = _fill_rect(c, x0 + frame, y0 + frame, x1 - frame, y1 - frame, rng.uniform(30, 230), rng.uniform(5, 40))
    area_m2 = (r[2] - r[0]) * (r[3] - r[1]) * c.texel_m ** 2
    side_m = math.sqrt(max(area_m2, 1e-6))
    add_shapes(c, int(rng.integers(3, 12)), (0.05 * side_m, 0.6 * side_m), r, contrast=110)
    add_glyphs(c, int(rng.integers(1, 6)), (0.06 * side_m, 0.25 * side_m), r, rotate_deg=8)


# --------------------------------------------------------------------------------------------
# Surfaces
# --------------------------------------------------------------------------------------------
def facade(rng: np.random.Generator, w_m: float, h_m: float, texel_m: float) -> np.ndarray:
    """A building facade: a wall material (brick, panels or plaster), storeys of windows each unlike the others,
    a ground floor of doors and shop signs, pipes, stains, graffiti and posters."""
    c = _Canvas(rng, w_m, h_m, texel_m)
    c.img[:] = rng.uniform(90, 180)
    material = rng.choice(["brick", "panels", "plaster"])
    if material == "brick":
        _elements(c, rng.uniform(0.22, 0.3), rng.uniform(0.065, 0.09), 0.012, rng.uniform(6, 14),
                  rng.uniform(-25, 25), stagger=True)
    elif material == "panels":
        _elements(c, rng.uniform(1.0, 2.5), rng.uniform(0.6, 1.5), 0.02, rng.uniform(8, 18), -30, stagger=False)
    add_noise(c, [(3.0, 14), (0.6, 8), (0.12, 6), (0.03, 4)])
    storey = rng.uniform(2.8, 3.6)
    n_storeys = max(1, int(h_m / storey))
    win_w, win_h = rng.uniform(0.8, 1.6), rng.uniform(1.2, 1.9)
    pitch = win_w + rng.uniform(0.8, 2.0)
    n_cols = max(1, int((w_m - 0.6) / pitch))
    margin = (w_m - n_cols * pitch) / 2 + (pitch - win_w) / 2
    frame_tone = rng.uniform(20, 235)
    for s in range(n_storeys):
        y_top = h_m - (s + 1) * storey + rng.uniform(0.6, 0.9)
        for k in range(n_cols):
            x = margin + k * pitch + rng.normal(0, 0.04)
            if s == 0:
                if rng.random() < 0.35:  # a door
                    dw, dh = rng.uniform(0.9, 1.8), rng.uniform(2.0, 2.5)
                    _door(c, c.px(x), c.px(h_m - dh), c.px(x + dw), c.px(h_m))
                elif rng.random() < 0.5:  # a shop window with its sign
                    _window(c, c.px(x - 0.2), c.px(h_m - 2.4), c.px(x + win_w + 0.4), c.px(h_m - 0.3),
                            frame_tone)
                    _picture(c, c.px(x - 0.3), c.px(h_m - 3.0), c.px(x + win_w + 0.5), c.px(h_m - 2.5))
                continue
            if rng.random() < 0.08:
                continue
            ww, wh = win_w * rng.uniform(0.96, 1.04), win_h * rng.uniform(0.96, 1.04)
            _window(c, c.px(x), c.px(y_top), c.px(x + ww), c.px(y_top + wh), frame_tone)
    for _ in range(int(rng.integers(0, 3))):  # drain pipes
        x = int(rng.uniform(0, c.w))
        cv2.line(c.img, (x, 0), (x + int(rng.normal(0, 3)), c.h), rng.uniform(20, 230),
                 max(1, int(c.px(rng.uniform(0.06, 0.12)))), cv2.LINE_AA)
    # stains: dark, large, soft
    c.img += -20 * np.maximum(0, _noise(rng, c.h, c.w, c.px(rng.uniform(1.0, 3.0)))) * rng.uniform(0.3, 1.0)
    area = w_m * h_m
    ground = (0, max(0, c.h - int(c.px(2.6))), c.w, c.h)
    add_shapes(c, int(area * 0.5), (0.1, 1.2), ground)  # graffiti
    add_glyphs(c, int(area * 0.15) + 2, (0.12, 0.5), ground)
    for _ in range(int(area / 25) + 1):  # posters
        pw, ph = rng.uniform(0.4, 1.2), rng.uniform(0.5, 1.5)
        px, py = _spot(rng, 0, w_m - pw), _spot(rng, max(0, h_m - 2.5), h_m - ph)
        _picture(c, c.px(px), c.px(py), c.px(px + pw), c.px(py + ph))
    add_shapes(c, int(area * 0.4), (0.05, 0.8), contrast=50)
    add_glyphs(c, int(area * 0.05) + 1, (0.2, 0.8))
    return c.uint8()


def _window(c: _Canvas, x0, y0, x1, y1, frame_tone: float) -> None:
    rng = c.rng
    fw = max(1.0, c.px(rng.uniform(0.04, 0.12)))
    _fill_rect(c, x0, y0, x1, y1, frame_tone + rng.normal(0, 10))
    gx0, gy0, gx1, gy1 = _fill_rect(c, x0 + fw, y0 + fw, x1 - fw, y1 - fw, rng.uniform(15, 90), rng.uniform(5, 25))
    if gx1 - gx0 < 3 or gy1 - gy0 < 3:
        return
    g = c.img[gy0:gy1, gx0:gx1]
    g += np.linspace(rng.uniform(-20, 20), rng.uniform(-20, 20), gy1 - gy0, dtype=np.float32)[:, None]
    if rng.random() < 0.6:  # a curtain or blind covering part of it
        cover = rng.uniform(0.2, 0.9)
        if rng.random() < 0.5:
            _fill_rect(c, gx0, gy0, gx1, gy0 + cover * (gy1 - gy0), rng.uniform(120, 240), rng.uniform(5, 25))
        else:
            _fill_rect(c, gx0, gy0, gx0 + cover * (gx1 - gx0), gy1, rng.uniform(120, 240), rng.uniform(5, 25))
    add_shapes(c, int(rng.integers(0, 4)), (0.05, 0.5), (gx0, gy0, gx1, gy1), contrast=80)
    if rng.random() < 0.3:
        add_glyphs(c, 1, (0.08, 0.3), (gx0, gy0, gx1, gy1), rotate_deg=5)
    for _ in range(int(rng.integers(0, 3))):  # mullions
        if rng.random() < 0.5:
            x = int(rng.uniform(gx0, gx1))
            cv2.line(c.img, (x, gy0), (x, gy1), frame_tone, max(1, int(fw / 2)))
        else:
            y = int(rng.uniform(gy0, gy1))
            cv2.line(c.img, (gx0, y), (gx1, y), frame_tone, max(1, int(fw / 2)))
    if rng.random() < 0.5:  # a sill
        _fill_rect(c, x0 - fw, y1, x1 + fw, y1 + 1.5 * fw, rng.uniform(60, 230))


def _door(c: _Canvas, x0, y0, x1, y1) -> None:
    rng = c.rng
    r = _fill_rect(c, x0, y0, x1, y1, rng.uniform(20, 220), rng.uniform(3, 15))
    inset = max(1, int((r[2] - r[0]) * 0.12))
    cv2.rectangle(c.img, (r[0] + inset, r[1] + inset), (r[2] - inset, (r[1] + r[3]) // 2), rng.uniform(10, 245),
                  max(1, inset // 3))
    hx, hy = int(r[0] + (r[2] - r[0]) * rng.uniform(0.75, 0.9)), int((r[1] + r[3]) / 2 + (r[3] - r[1]) * 0.05)
    cv2.circle(c.img, (hx, hy), max(1, inset // 2), rng.uniform(0, 255), -1, cv2.LINE_AA)
    add_glyphs(c, 1, (0.05, 0.15), (r[0], r[1], r[2], (r[1] + r[3]) // 2), rotate_deg=3)


def pavement(rng: np.random.Generator, w_m: float, h_m: float, texel_m: float) -> np.ndarray:
    """Outdoor ground: slabs or setts with per-element tone, cracks, manholes, painted markings, leaves."""
    c = _Canvas(rng, w_m, h_m, texel_m)
    c.img[:] = rng.uniform(100, 160)
    if rng.random() < 0.5:
        _elements(c, rng.uniform(0.5, 0.9), rng.uniform(0.4, 0.7), 0.015, rng.uniform(5, 12), -18, stagger=True)
    else:
        _elements(c, rng.uniform(0.12, 0.2), rng.uniform(0.1, 0.15), 0.012, rng.uniform(6, 14), -15, stagger=True)
    add_noise(c, [(8.0, 16), (2.0, 10), (0.4, 7), (0.08, 5)])
    area = w_m * h_m
    for _ in range(int(area / 60) + 1):  # cracks
        p = rng.uniform([0, 0], [c.w, c.h])
        pts = (p + np.cumsum(rng.normal(0, c.px(0.3), (int(rng.integers(3, 9)), 2)), 0)).astype(np.int32)
        cv2.polylines(c.img, [pts], False, rng.uniform(30, 80), 1, cv2.LINE_AA)
    for _ in range(int(area / 300) + 1):  # manholes
        p = (int(rng.uniform(0, c.w)), int(rng.uniform(0, c.h)))
        r = int(c.px(rng.uniform(0.3, 0.45)))
        cv2.circle(c.img, p, r, rng.uniform(40, 90), -1, cv2.LINE_AA)
        add_glyphs(c, 1, (0.06, 0.12), (p[0] - r // 2, p[1] - r // 2, p[0] + r // 2, p[1] + r // 2), rotate_deg=180)
    for _ in range(int(area / 80) + 1):  # painted markings
        p = np.array([rng.uniform(0, c.w), rng.uniform(0, c.h)])
        d = rng.normal(0, 1, 2)
        d /= np.linalg.norm(d)
        q = p + d * c.px(rng.uniform(1, 6))
        cv2.line(c.img, tuple(p.astype(int)), tuple(q.astype(int)), rng.uniform(200, 250),
                 max(1, int(c.px(rng.uniform(0.08, 0.15)))), cv2.LINE_AA)
    add_glyphs(c, int(area / 40) + 2, (0.3, 1.2), rotate_deg=180)
    add_shapes(c, int(area * 0.6), (0.05, 0.6), contrast=60)
    add_shapes(c, int(area * 0.05) + 2, (0.5, 2.5), contrast=35)
    return c.uint8()


def wall(rng: np.random.Generator, w_m: float, h_m: float, texel_m: float) -> np.ndarray:
    """An indoor wall: paint or wallpaper noise, posters, framed pictures, a door, switches, a whiteboard."""
    c = _Canvas(rng, w_m, h_m, texel_m)
    c.img[:] = rng.uniform(120, 210)
    add_noise(c, [(2.0, 8), (0.4, 6), (0.08, 5), (0.02, 3)])
    if rng.random() < 0.4:  # a wainscot of panels along the bottom
        top = int(c.h - c.px(rng.uniform(0.7, 1.1)))
        _elements(c, rng.uniform(0.3, 0.9), h_m, 0.01, 10, -25, stagger=False, region=(0, top, c.w, c.h))
    n_items = int(w_m * rng.uniform(0.8, 1.4)) + 1
    for _ in range(n_items):
        kind = rng.random()
        if kind < 0.55:
            pw, ph = rng.uniform(0.3, 1.2), rng.uniform(0.3, 1.0)
            px, py = _spot(rng, 0, w_m - pw), _spot(rng, 0.4, h_m - ph - 0.8)
            _picture(c, c.px(px), c.px(py), c.px(px + pw), c.px(py + ph))
        elif kind < 0.7:  # a whiteboard with scribbles
            pw, ph = rng.uniform(1.0, 2.0), rng.uniform(0.7, 1.2)
            px, py = _spot(rng, 0, w_m - pw), _spot(rng, 0.4, h_m - ph - 0.9)
            r = _fill_rect(c, c.px(px), c.px(py), c.px(px + pw), c.px(py + ph), rng.uniform(225, 245), 3)
            add_glyphs(c, int(rng.integers(4, 12)), (0.04, 0.12), r, rotate_deg=6, contrast=150)
            add_shapes(c, int(rng.integers(2, 8)), (0.05, 0.4), r, contrast=150)
        elif kind < 0.8:
            dw = rng.uniform(0.8, 1.0)
            px = _spot(rng, 0, w_m - dw)
            _door(c, c.px(px), c.px(h_m - 2.05), c.px(px + dw), c.px(h_m))
        else:  # switches, sockets, signs
            add_shapes(c, int(rng.integers(1, 4)), (0.06, 0.15), contrast=60)
            add_glyphs(c, 1, (0.05, 0.15), rotate_deg=4)
    add_shapes(c, int(w_m * h_m * 3), (0.03, 0.3), contrast=45)
    add_glyphs(c, int(w_m * h_m * 0.3) + 1, (0.03, 0.2), contrast=60)
    return c.uint8()


def floor(rng: np.random.Generator, w_m: float, h_m: float, texel_m: float) -> np.ndarray:
    """An indoor floor: wood planks with grain, or tiles; rugs, scuffs and things left lying around."""
    c = _Canvas(rng, w_m, h_m, texel_m)
    c.img[:] = rng.uniform(90, 170)
    if rng.random() < 0.6:
        _elements(c, rng.uniform(0.8, 2.0), rng.uniform(0.1, 0.2), 0.004, rng.uniform(8, 16), -25, stagger=False)
        c.img += 10 * _noise(rng, c.h, c.w, c.px(0.02), aspect=12.0)  # grain along the planks
    else:
        _elements(c, rng.uniform(0.3, 0.6), rng.uniform(0.3, 0.6), 0.006, rng.uniform(6, 14), -30, stagger=False)
    add_noise(c, [(2.0, 10), (0.3, 6), (0.05, 4), (0.015, 3)])
    area = w_m * h_m
    for _ in range(int(area / 25) + 1):  # rugs
        rw, rh = rng.uniform(1.0, 2.5), rng.uniform(0.8, 1.8)
        px, py = _spot(rng, 0, w_m - rw), _spot(rng, 0, h_m - rh)
        r = _fill_rect(c, c.px(px), c.px(py), c.px(px + rw), c.px(py + rh), rng.uniform(40, 220), 20)
        add_shapes(c, int(rng.integers(5, 20)), (0.05, 0.5), r, contrast=90)
    add_shapes(c, int(area * 3), (0.03, 0.4), contrast=60)
    add_glyphs(c, int(area * 0.2) + 1, (0.05, 0.3), rotate_deg=180)
    return c.uint8()


def ceiling(rng: np.random.Generator, w_m: float, h_m: float, texel_m: float) -> np.ndarray:
    """A plain ceiling: faint noise and a few lights and vents at random places (little to match, as real ones)."""
    c = _Canvas(rng, w_m, h_m, texel_m)
    c.img[:] = rng.uniform(190, 225)
    add_noise(c, [(2.0, 5), (0.3, 3), (0.05, 2)])
    for _ in range(int(w_m * h_m / 6) + 1):
        lw, lh = rng.uniform(0.3, 1.2), rng.uniform(0.2, 0.6)
        px, py = _spot(rng, 0, w_m - lw), _spot(rng, 0, h_m - lh)
        _fill_rect(c, c.px(px), c.px(py), c.px(px + lw), c.px(py + lh), rng.uniform(230, 255), 2)
        add_shapes(c, 2, (0.05, 0.2), (int(c.px(px)), int(c.px(py)), int(c.px(px + lw)), int(c.px(py + lh))))
    return c.uint8()


def furniture(rng: np.random.Generator, w_m: float, h_m: float, texel_m: float) -> np.ndarray:
    """The side of a cabinet, table, crate or kiosk: wood grain or paint, edges, labels and things on it."""
    c = _Canvas(rng, w_m, h_m, texel_m)
    c.img[:] = rng.uniform(50, 200)
    c.img += 12 * _noise(rng, c.h, c.w, c.px(0.02), aspect=float(rng.choice([0.1, 10.0])))
    add_noise(c, [(1.0, 8), (0.2, 6), (0.04, 4)])
    b = max(1, int(c.px(0.02)))
    cv2.rectangle(c.img, (0, 0), (c.w - 1, c.h - 1), rng.uniform(20, 235), b)
    area = w_m * h_m
    for _ in range(int(area * 2) + 1):
        pw, ph = min(w_m * 0.8, rng.uniform(0.1, 0.5)), min(h_m * 0.8, rng.uniform(0.08, 0.4))
        px, py = _spot(rng, 0, w_m - pw), _spot(rng, 0, h_m - ph)
        _picture(c, c.px(px), c.px(py), c.px(px + pw), c.px(py + ph))
    add_shapes(c, int(area * 8) + 3, (0.02, 0.3), contrast=70)
    add_glyphs(c, int(area * 2) + 1, (0.03, 0.12), contrast=90)
    return c.uint8()


SURFACES = {"facade": facade, "pavement": pavement, "wall": wall, "floor": floor, "ceiling": ceiling,
            "furniture": furniture}
