"""`camnet calibrate export`: a calibration, collected from the network's status replies (docs/daemon.md,
"Export") or read from a file, written in one of FORMATS (docs/formats.md, "Other tools' formats"): the shared
calibration JSON (camnet.calibration/1), OpenCV FileStorage YAML, COLMAP text (cameras.txt, images.txt,
points3D.txt in a directory), anipose / Pose2Sim calibration.toml, or a Blender script that builds the cameras.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from camnet.calib.formats import Calibration, CameraPose, read_intrinsics
from camnet.calib.interop import read_any_calibration, write_anipose_toml, write_colmap_text, write_opencv_yaml
from camnet.errors import CalibrationError, InputError
from camnet.geometry.camera import PinholeCamera

FORMATS = ("json", "opencv", "colmap", "anipose", "pose2sim", "blender")
__all__ = ["FORMATS", "calibration_from_files", "calibration_from_status", "write_anipose_toml", "write_colmap_text",
           "write_export", "write_opencv_yaml"]


def calibration_from_status(snapshot: dict, wand_length_m: float | None = None) -> tuple[Calibration, dict]:
    """The nodes' poses in the frame of the lowest reference any of them holds; the others are listed as
    uncalibrated with the reason. Returns (calibration, intrinsics by camera id)."""
    nodes = snapshot["nodes"]
    refs = [s["pose"]["reference"] for s in nodes.values() if s.get("pose")]
    if not refs:
        raise CalibrationError(f"no node of network {snapshot['network']!r} is calibrated yet "
                               f"({len(nodes)} answered)")
    ref = min(refs)
    cams: dict[str, CameraPose] = {}
    unc: dict[str, str] = {}
    intr: dict[str, PinholeCamera] = {}
    for nid, s in nodes.items():
        cid = str(nid)
        i = s["intrinsics"]
        intr[cid] = PinholeCamera(int(i["width"]), int(i["height"]), float(i["fx"]), float(i["fy"]),
                                  float(i["cx"]), float(i["cy"]), tuple(float(x) for x in i["dist"]))
        p = s.get("pose")
        if p is None:
            unc[cid] = "not calibrated"
        elif p["reference"] != ref:
            unc[cid] = f"in the frame of camera {p['reference']}, not linked to {ref}"
        else:
            cams[cid] = CameraPose(np.asarray(p["R_world_camera"]), np.asarray(p["t_world_camera"]),
                                   np.asarray(p["covariance"]), {"hops": p.get("hops", 0)})
    if str(ref) not in cams:  # the reference holds no estimate of itself while it has no neighbour pose
        cams[str(ref)] = CameraPose(np.eye(3), np.zeros(3), np.zeros((6, 6)), {"hops": 0})
        unc.pop(str(ref), None)
    for s in nodes.values():
        if wand_length_m is None and s.get("wand_length_m"):
            wand_length_m = float(s["wand_length_m"])
    cal = Calibration(str(ref), float(wand_length_m or 0.0) or 1.0, cams, unc or None,
                      {"source": f"camnet calibrate export, network {snapshot['network']}",
                       "nodes_answering": len(nodes)})
    return cal, intr


def calibration_from_files(source: str | Path, intrinsics: str | Path | None = None
                           ) -> tuple[Calibration, dict[str, PinholeCamera]]:
    """A calibration file of any format camnet reads (`interop.read_any_calibration`) with its intrinsics: the
    ones the file carries, replaced camera by camera by those of `intrinsics` (an intrinsics JSON) when given."""
    foreign = read_any_calibration(source)
    intr = dict(foreign.intrinsics)
    if intrinsics is not None:
        intr.update(read_intrinsics(intrinsics))
    return foreign.calibration, intr


def write_export(cal: Calibration, intr: dict[str, PinholeCamera], fmt: str, path: str | Path, *,
                 sensor_width_mm: float = 36.0) -> list[Path]:
    """Write `cal` as `fmt` (one of FORMATS) at `path` (a directory for colmap); returns the files written."""
    path = Path(path)
    if fmt not in FORMATS:
        raise InputError(f"must be one of {', '.join(FORMATS)}, found {fmt!r}", where="--format")
    if fmt == "json":
        from camnet.calib.formats import write_calibration

        write_calibration(path, cal)
        return [path]
    if fmt == "opencv":
        return [write_opencv_yaml(cal, intr, path)]
    if fmt in ("anipose", "pose2sim"):  # one file both tools load (docs/formats.md)
        return [write_anipose_toml(cal, intr, path)]
    if fmt == "blender":
        from camnet.calib.blender import write_blender_script

        return [write_blender_script(cal, intr, path, sensor_width_mm=sensor_width_mm)]
    return write_colmap_text(cal, intr, path)
