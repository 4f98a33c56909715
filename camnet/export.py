"""`camnet calibrate export`: the network's calibration collected from the status replies into one file
(docs/daemon.md, "Export"): the shared calibration JSON (camnet.calibration/1), OpenCV FileStorage YAML,
or COLMAP text (cameras.txt, images.txt, points3D.txt in a directory).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from camnet.calib.formats import Calibration, CameraPose, sorted_ids
from camnet.errors import CalibrationError, InputError
from camnet.geometry.camera import PinholeCamera

FORMATS = ("json", "opencv", "colmap")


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


def write_export(cal: Calibration, intr: dict[str, PinholeCamera], fmt: str, path: str | Path) -> list[Path]:
    if fmt not in FORMATS:
        raise InputError(f"--format must be one of {', '.join(FORMATS)}, found {fmt!r}", where="--format")
    path = Path(path)
    if fmt == "json":
        from camnet.calib.formats import write_calibration

        write_calibration(path, cal)
        return [path]
    if fmt == "opencv":
        return [write_opencv_yaml(cal, intr, path)]
    return write_colmap_text(cal, intr, path)


def write_opencv_yaml(cal: Calibration, intr: dict[str, PinholeCamera], path: Path) -> Path:
    """OpenCV FileStorage: per camera `camera_<id>` with image_width/height, camera_matrix, distortion_coefficients,
    R_world_camera, t_world_camera and (OpenCV's own convention, x_cam = R x_world + t) R_camera_world,
    t_camera_world."""
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if not fs.isOpened():
        raise InputError("cannot write an OpenCV FileStorage file there", where=str(path))
    try:
        fs.write("format", "camnet.calibration/1 (OpenCV FileStorage)")
        fs.write("reference_camera", cal.reference_camera)
        fs.write("wand_length_m", float(cal.wand_length_m))
        fs.write("camera_ids", ",".join(sorted_ids(cal.cameras)))
        for cid in sorted_ids(cal.cameras):
            c, k = cal.cameras[cid], intr[cid]
            R_cw = np.asarray(c.R_world_camera).T
            t_cw = -R_cw @ np.asarray(c.t_world_camera)
            fs.startWriteStruct(f"camera_{cid}", cv2.FileNode_MAP)
            fs.write("image_width", int(k.width))
            fs.write("image_height", int(k.height))
            fs.write("camera_matrix", np.array([[k.fx, 0, k.cx], [0, k.fy, k.cy], [0, 0, 1]], float))
            fs.write("distortion_coefficients", np.asarray(k.dist, float).reshape(1, 5))
            fs.write("R_world_camera", np.asarray(c.R_world_camera, float))
            fs.write("t_world_camera", np.asarray(c.t_world_camera, float).reshape(3, 1))
            fs.write("R_camera_world", R_cw)
            fs.write("t_camera_world", t_cw.reshape(3, 1))
            if c.covariance is not None:
                fs.write("covariance", np.asarray(c.covariance, float))
            fs.endWriteStruct()
    finally:
        fs.release()
    return path


def write_colmap_text(cal: Calibration, intr: dict[str, PinholeCamera], out_dir: Path) -> list[Path]:
    """COLMAP's text model (cameras.txt, images.txt, empty points3D.txt). COLMAP stores world→camera:
    QW QX QY QZ = R_camera_world, TX TY TZ = t_camera_world. OPENCV model (fx fy cx cy k1 k2 p1 p2), or
    FULL_OPENCV when k3 ≠ 0. Image names are `<camera id>.png` (camnet has no images of its own)."""
    from scipy.spatial.transform import Rotation

    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("COLMAP text is a directory of three files; give a directory", where=str(out_dir))
    out_dir.mkdir(parents=True, exist_ok=True)
    ids = sorted_ids(cal.cameras)
    cam_lines, img_lines = [], []
    for n, cid in enumerate(ids, start=1):
        k = intr[cid]
        k1, k2, p1, p2, k3 = k.dist
        if k3 == 0.0:
            params = [k.fx, k.fy, k.cx, k.cy, k1, k2, p1, p2]
            model = "OPENCV"
        else:
            params = [k.fx, k.fy, k.cx, k.cy, k1, k2, p1, p2, k3, 0.0, 0.0, 0.0]
            model = "FULL_OPENCV"
        cam_lines.append(f"{n} {model} {k.width} {k.height} " + " ".join(f"{v:.10g}" for v in params))
        c = cal.cameras[cid]
        R_cw = np.asarray(c.R_world_camera).T
        t_cw = -R_cw @ np.asarray(c.t_world_camera)
        x, y, z, w = Rotation.from_matrix(R_cw).as_quat()
        q = np.array([w, x, y, z])
        q = q if q[0] >= 0 else -q
        img_lines.append(f"{n} " + " ".join(f"{v:.12g}" for v in (*q, *t_cw)) + f" {n} {cid}.png")
        img_lines.append("")  # no 2D points
    paths = [out_dir / "cameras.txt", out_dir / "images.txt", out_dir / "points3D.txt"]
    paths[0].write_text("# Camera list with one line of data per camera:\n"
                        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
                        f"# Number of cameras: {len(ids)}\n" + "\n".join(cam_lines) + "\n")
    paths[1].write_text("# Image list with two lines of data per image:\n"
                        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
                        "#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
                        f"# Number of images: {len(ids)}, mean observations per image: 0\n"
                        + "\n".join(img_lines) + "\n")
    paths[2].write_text("# 3D point list (empty: camnet exports camera poses only)\n")
    return paths
