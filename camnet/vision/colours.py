"""Named LED colours: a hue for the detector and an emission colour for the mock camera.

Hues are in degrees on the usual 0–360 circle (OpenCV's 8-bit HSV stores hue / 2).
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

from camnet.errors import InputError

NAMED_HUES_DEG = {
    "red": 0.0, "orange": 30.0, "yellow": 60.0, "green": 120.0, "cyan": 180.0, "blue": 240.0,
    "violet": 270.0, "magenta": 300.0,
}
# target markers (camnet.vision.markers, mock://targets): 60° apart on the hue circle, one per target in turn
MARKER_COLOURS = ("red", "yellow", "green", "cyan", "blue", "magenta")


@dataclass(frozen=True)
class LedColour:
    name: str
    hue_deg: float

    @property
    def emission_bgr(self) -> tuple[float, float, float]:
        """Linear emission (B, G, R), peak channel 1: a narrow-band LED leaks little into the other channels."""
        r, g, b = colorsys.hsv_to_rgb(self.hue_deg / 360.0, 0.93, 1.0)
        return (b, g, r)


def parse_colour(text: str, *, where: str = "colour") -> LedColour:
    """'red', 'green', ... or a hue in degrees ('hue:200' or '200')."""
    t = str(text).strip().lower()
    if t in NAMED_HUES_DEG:
        return LedColour(t, NAMED_HUES_DEG[t])
    num = t.removeprefix("hue:")
    try:
        h = float(num)
    except ValueError:
        raise InputError(f"unknown colour {text!r}; expected one of {', '.join(NAMED_HUES_DEG)} or a hue in "
                         f"degrees such as hue:200", where=where) from None
    if not 0.0 <= h < 360.0:
        raise InputError(f"hue must be in [0, 360) degrees, found {h}", where=where)
    return LedColour(f"hue:{h:g}", h)


def hue_distance_deg(a_deg: float, b_deg: float) -> float:
    d = abs(a_deg - b_deg) % 360.0
    return min(d, 360.0 - d)
