"""Annotated snapshots for a person: every candidate blob marked with its verdict, zoomed insets of the LEDs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from camnet.vision.detector import Detection


def annotate(image: np.ndarray, det: Detection, *, title: str = "", truth_uv: np.ndarray | None = None) -> np.ndarray:
    import cv2

    out = image.copy()
    h, w = out.shape[:2]
    for b in det.blobs:
        u, v = (int(round(x)) for x in b.uv)
        if b.reject is not None:  # grey: rejected, with the reason
            cv2.rectangle(out, (u - 6, v - 6), (u + 6, v + 6), (160, 160, 160), 1)
            cv2.putText(out, b.reject, (u + 8, v - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (200, 200, 200), 1,
                        cv2.LINE_AA)
        elif b is not det.blob1 and b is not det.blob2:  # orange: of an LED's colour but not chosen
            cv2.rectangle(out, (u - 7, v - 7), (u + 7, v + 7), (0, 140, 255), 1)
            cv2.putText(out, f"LED{b.led}?", (u + 9, v - 9), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 140, 255), 1,
                        cv2.LINE_AA)
    if truth_uv is not None:
        for p in truth_uv:
            if np.all(np.isfinite(p)):
                cv2.drawMarker(out, (int(round(p[0])), int(round(p[1]))), (255, 255, 0), cv2.MARKER_TILTED_CROSS, 8, 1)
    insets = []
    for i, (uv, blob) in enumerate(((det.uv1, det.blob1), (det.uv2, det.blob2))):
        if uv is None:
            continue
        u, v = (int(round(x)) for x in uv)
        cv2.circle(out, (u, v), 14, (0, 255, 255), 2, cv2.LINE_AA)
        label = f"LED{i + 1} ({uv[0]:.2f}, {uv[1]:.2f}) area {blob.area_px} px, peak {blob.peak}"
        cv2.putText(out, label, (u + 16, v + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 255, 255), 1, cv2.LINE_AA)
        r = 12
        x0, y0 = max(u - r, 0), max(v - r, 0)
        crop = image[y0:min(v + r + 1, h), x0:min(u + r + 1, w)]
        if crop.size:
            zoom = cv2.resize(crop, None, fx=8, fy=8, interpolation=cv2.INTER_NEAREST)
            cx, cy = (uv[0] - x0 + 0.5) * 8, (uv[1] - y0 + 0.5) * 8  # pixel centres at integer coordinates
            cv2.drawMarker(zoom, (int(cx), int(cy)), (0, 255, 255), cv2.MARKER_CROSS, 20, 1)
            cv2.putText(zoom, f"LED{i + 1} x8", (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 255, 255), 1)
            insets.append(zoom)
    x = w
    for z in insets:  # top-right corner
        zh, zw = z.shape[:2]
        if zw < x and zh < h:
            out[0:zh, x - zw:x] = z
            cv2.rectangle(out, (x - zw, 0), (x - 1, zh - 1), (255, 255, 255), 1)
            x -= zw + 4
    status = f"{title} status: {det.status} ({det.mode}); candidates {len(det.blobs)}"
    cv2.putText(out, status, (8, h - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(out, status, (8, h - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def write_snapshot(path: str | Path, image: np.ndarray) -> Path:
    import cv2

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image):
        from camnet.errors import InputError

        raise InputError("could not write the snapshot (is the folder writable and the suffix .png/.jpg?)",
                         where=str(path))
    return path
