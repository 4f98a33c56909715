"""Detections → rows of the shared observations format (camera_id,timestamp,u1,v1,u2,v2)."""

from __future__ import annotations

import numpy as np

from camnet.calib.formats import Observations
from camnet.vision.detector import Detection


class ObservationRecorder:
    """Collects one row per frame with at least one LED; a missing LED's cells stay empty (NaN)."""

    def __init__(self) -> None:
        self._cam: list[str] = []
        self._t: list[float] = []
        self._a: list[tuple[float, float]] = []
        self._b: list[tuple[float, float]] = []

    def __len__(self) -> int:
        return len(self._t)

    def add(self, camera_id: str, timestamp_s: float, det: Detection) -> bool:
        if det.uv1 is None and det.uv2 is None:
            return False
        nan = (float("nan"), float("nan"))
        self._cam.append(str(camera_id))
        self._t.append(float(timestamp_s))
        self._a.append(nan if det.uv1 is None else (float(det.uv1[0]), float(det.uv1[1])))
        self._b.append(nan if det.uv2 is None else (float(det.uv2[0]), float(det.uv2[1])))
        return True

    def observations(self) -> Observations:
        uv1 = np.array(self._a, dtype=float).reshape(-1, 2)
        uv2 = np.array(self._b, dtype=float).reshape(-1, 2)
        return Observations(np.array(self._cam, dtype=object), np.array(self._t, dtype=float), uv1, uv2)
