"""Other tools' calibration files (docs/formats.md, "Other tools' formats"): anipose / Pose2Sim `calibration.toml`
(read and write), OpenCV FileStorage YAML (camnet's own export, and a plain file with per-camera K, dist, R/rvec,
T; read and write), COLMAP text (write). They are views of a calibration, never a replacement of
calibration.json.

Every one of them stores the pose world→camera, OpenCV's `x_cam = R X_world + t` (T_cam_world); camnet stores
T_world_cam. Readers give `Foreign`: the poses as a `Calibration` (camnet's convention) and the intrinsics the
file carries.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from camnet.calib.formats import (
    Calibration,
    CameraPose,
    atomic_text,
    check_rotation,
    read_calibration,
    sorted_ids,
)
from camnet.errors import InputError
from camnet.geometry import so3
from camnet.geometry.camera import PinholeCamera

ANIPOSE_FORMATS = ("anipose", "pose2sim")
# Pose2Sim's reader skips these top-level tables besides `metadata` (Pose2Sim/common.py, retrieve_calib_params)
_TOML_NON_CAMERA_TABLES = ("metadata", "capture_volume", "charuco", "checkerboard")
OPENCV_SUFFIXES = (".yaml", ".yml", ".xml")


@dataclass
class Foreign:
    """What a calibration file of any supported format holds, in camnet's conventions."""

    calibration: Calibration  # poses T_world_cam in the file's world frame and unit
    intrinsics: dict[str, PinholeCamera] = field(default_factory=dict)  # the cameras whose model the file carries
    format: str = "camnet"  # camnet, anipose (anipose or Pose2Sim TOML), opencv
    unit_known: bool = True  # False: the file does not say its length unit (anipose: the board's unit)


# --------------------------------------------------------------------------------------------
# Shared checks
# --------------------------------------------------------------------------------------------
def _array(value, name: str, shape: tuple[int, ...], *, where: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"'{name}' must be numbers of shape {shape}, found {value!r}", where=where) from None
    if a.size == math.prod(shape) and a.shape != shape and len(shape) == 1:
        a = a.reshape(shape)  # a 3x1 or 1x3 matrix for a 3-vector
    if a.shape != shape:
        raise InputError(f"'{name}' must have shape {shape}, found {a.shape}", where=where)
    if not np.all(np.isfinite(a)):
        raise InputError(f"'{name}' has non-finite values", where=where)
    return a


def camera_from_matrix(K_px, dist, width, height, *, where: str, k_name: str = "matrix",
                       dist_name: str = "distortions") -> PinholeCamera:
    """camnet's model from an OpenCV camera matrix (zero skew) and 0, 4, 5 or more distortion coefficients (the
    ones past k3 must be zero: camnet models k1, k2, p1, p2, k3)."""
    K = _array(K_px, k_name, (3, 3), where=where)
    if K[0, 1] != 0.0 or K[1, 0] != 0.0 or K[2, 0] != 0.0 or K[2, 1] != 0.0 or K[2, 2] != 1.0:
        raise InputError(f"'{k_name}' must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew), found "
                         f"{K.tolist()}", where=where)
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(f"'{k_name}': fx and fy must be > 0, found {K[0, 0]:g} and {K[1, 1]:g}", where=where)
    try:
        d = np.asarray([] if dist is None else dist, dtype=float).ravel()
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"'{dist_name}' must be a list of numbers, found {dist!r:.80}", where=where) from None
    if not np.all(np.isfinite(d)):
        raise InputError(f"'{dist_name}' has non-finite values", where=where)
    if len(d) not in (0, 4) and len(d) < 5:
        raise InputError(f"'{dist_name}' must have 4 or 5 values [k1, k2, p1, p2(, k3)], found {len(d)}",
                         where=where)
    if np.any(d[5:] != 0.0):
        raise InputError(f"'{dist_name}' has non-zero coefficients past k3 ({d[5:].tolist()}); camnet models "
                         "k1, k2, p1, p2, k3 only", where=where)
    d5 = [*d[:5].tolist(), *[0.0] * (5 - min(len(d), 5))]
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < 2**31 or v != int(v):
            raise InputError(f"image {name} must be a whole number of pixels > 0, found {v!r}", where=where)
    return PinholeCamera(int(width), int(height), float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]),
                         tuple(d5))


def _pose_from_cam_world(R_cam_world: np.ndarray, t_cam_world: np.ndarray, *, where: str,
                         name: str = "rotation") -> CameraPose:
    check_rotation(R_cam_world, name, where=where)
    R_world_cam = R_cam_world.T
    return CameraPose(R_world_cam, -R_world_cam @ t_cam_world)


def _cam_world(pose: CameraPose) -> tuple[np.ndarray, np.ndarray]:
    R_cam_world = np.asarray(pose.R_world_camera, float).T
    return R_cam_world, -R_cam_world @ np.asarray(pose.t_world_camera, float)


def _reference(poses: dict[str, CameraPose], stated: object) -> str:
    """The file's reference camera: the one it names, else one at the identity, else the lowest id."""
    if isinstance(stated, str) and stated in poses:
        return stated
    for cid in sorted_ids(poses):
        p = poses[cid]
        if np.allclose(p.R_world_camera, np.eye(3), atol=1e-9) and np.allclose(p.t_world_camera, 0.0, atol=1e-9):
            return cid
    return sorted_ids(poses)[0] if poses else ""


def _need_intrinsics(cal: Calibration, intr: dict[str, PinholeCamera], what: str) -> None:
    missing = [cid for cid in sorted_ids(cal.cameras) if cid not in intr]
    if missing:
        raise InputError(f"{what} needs the intrinsics of every calibrated camera; missing for camera(s) "
                         f"{', '.join(missing)}", where="--intrinsics")


# --------------------------------------------------------------------------------------------
# anipose / Pose2Sim calibration.toml
# --------------------------------------------------------------------------------------------
def anipose_tables(cal: Calibration, intr: dict[str, PinholeCamera]) -> dict:
    """The TOML document as a dict: `[cam_00]`, `[cam_01]`, ... in camnet's camera order, then `[metadata]`.

    Table names are zero-padded so that aniposelib (which loads `sorted(keys)`) and Pose2Sim (file order) see the
    cameras in the same order; `name` is the camnet camera id, by which both tools and camnet's reader match."""
    _need_intrinsics(cal, intr, "an anipose/Pose2Sim TOML")
    ids = sorted_ids(cal.cameras)
    digits = max(2, len(str(len(ids) - 1)))
    doc: dict = {}
    for n, cid in enumerate(ids):
        k = intr[cid]
        R_cam_world, t_cam_world = _cam_world(cal.cameras[cid])
        doc[f"cam_{n:0{digits}d}"] = {
            "name": cid,
            "size": [int(k.width), int(k.height)],
            "matrix": [[float(v) for v in row] for row in k.K],
            "distortions": [float(v) for v in k.dist],
            "rotation": [float(v) for v in so3.log(R_cam_world)],
            "translation": [float(v) for v in t_cam_world],
            "fisheye": False,
        }
    summary = cal.summary or {}
    meta = {
        "adjusted": True,  # bundle adjusted (anipose's own flag)
        "error": float(summary.get("residual_rms_px", 0.0)),
        "camnet_format": "camnet.calibration/1 (anipose/Pose2Sim TOML)",
        "camnet_unit": "m",
        "camnet_reference_camera": cal.reference_camera,
    }
    if math.isfinite(cal.wand_length_m):
        meta["camnet_wand_length_m"] = float(cal.wand_length_m)
    if cal.uncalibrated:
        meta["camnet_uncalibrated"] = sorted_ids(cal.uncalibrated)
    if cal.world_frame:
        meta["camnet_world_frame"] = str(cal.world_frame.get("description", cal.world_frame.get("method", "")))
    doc["metadata"] = meta
    return doc


def write_anipose_toml(cal: Calibration, intr: dict[str, PinholeCamera], path: str | Path) -> Path:
    import tomli_w

    doc = anipose_tables(cal, intr)
    path = Path(path)
    with atomic_text(path) as f:
        f.write("# camnet calibration for anipose / aniposelib (CameraGroup.load) and Pose2Sim: one table per camera,\n"
                "# rotation (Rodrigues) and translation map world to camera, x_cam = R x_world + t, in metres.\n")
        f.write(tomli_w.dumps(doc))
    return path


def read_anipose_toml(path: str | Path) -> Foreign:
    path = Path(path)
    if not path.is_file():
        raise InputError("calibration file not found", where=str(path))
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as e:
        raise InputError(f"not a UTF-8 text file ({e.reason} at byte {e.start})", where=str(path)) from None
    except ValueError as e:  # tomllib.TOMLDecodeError, or an integer past Python's digit limit
        raise InputError(f"not valid TOML: {e}", where=str(path)) from None
    poses: dict[str, CameraPose] = {}
    intr: dict[str, PinholeCamera] = {}
    for key, table in doc.items():
        if key in _TOML_NON_CAMERA_TABLES or not isinstance(table, dict):
            continue
        where = f"{path}: {key}"
        missing = [k for k in ("size", "matrix", "distortions", "rotation", "translation") if k not in table]
        if missing:
            raise InputError(f"missing key(s) {', '.join(repr(k) for k in missing)}; an anipose/Pose2Sim camera "
                             "table has name, size, matrix, distortions, rotation, translation", where=where)
        if table.get("fisheye", False):
            raise InputError("fisheye = true: camnet's camera model is OpenCV's pinhole with k1, k2, p1, p2, k3, "
                             "not the fisheye model", where=where)
        cid = str(table.get("name", key))
        if cid in poses:
            raise InputError(f"camera name {cid!r} appears twice", where=where)
        size = table["size"]
        if not isinstance(size, list) or len(size) != 2:
            raise InputError(f"'size' must be [width, height] in pixels, found {size!r}", where=where)
        intr[cid] = camera_from_matrix(table["matrix"], table["distortions"], size[0], size[1], where=where)
        rvec = _array(table["rotation"], "rotation", (3,), where=where)
        t_cam_world = _array(table["translation"], "translation", (3,), where=where)
        poses[cid] = _pose_from_cam_world(so3.exp(rvec), t_cam_world, where=where)
    if not poses:
        raise InputError("no camera table (expected [cam_0], [cam_1], ... with name, size, matrix, distortions, "
                         "rotation, translation)", where=str(path))
    meta = doc.get("metadata", {}) if isinstance(doc.get("metadata"), dict) else {}
    wand = meta.get("camnet_wand_length_m", math.nan)
    cal = Calibration(_reference(poses, meta.get("camnet_reference_camera")),
                      float(wand) if isinstance(wand, (int, float)) else math.nan, poses)
    return Foreign(cal, intr, "anipose", unit_known=meta.get("camnet_unit") == "m")


# --------------------------------------------------------------------------------------------
# OpenCV FileStorage (YAML / XML)
# --------------------------------------------------------------------------------------------
def write_opencv_yaml(cal: Calibration, intr: dict[str, PinholeCamera], path: Path) -> Path:
    """OpenCV FileStorage: per camera `camera_<id>` with image_width/height, camera_matrix, distortion_coefficients,
    R_world_camera, t_world_camera and (OpenCV's own convention, x_cam = R x_world + t) R_camera_world,
    t_camera_world."""
    import cv2

    _need_intrinsics(cal, intr, "an OpenCV FileStorage file")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if not fs.isOpened():
        raise InputError("cannot write an OpenCV FileStorage file there", where=str(path))
    try:
        fs.write("format", "camnet.calibration/1 (OpenCV FileStorage)")
        fs.write("reference_camera", cal.reference_camera)
        fs.write("wand_length_m", float(cal.wand_length_m))
        fs.write("camera_ids", ",".join(sorted_ids(cal.cameras)))
        if cal.world_frame:
            fs.write("world_frame", str(cal.world_frame.get("description", cal.world_frame.get("method", ""))))
            fs.write("T_world_calib", np.asarray(cal.world_frame["T_world_calib"], float))
        for cid in sorted_ids(cal.cameras):
            c, k = cal.cameras[cid], intr[cid]
            R_cw, t_cw = _cam_world(c)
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


def _fs_value(node):
    """A FileNode as a NumPy array (matrix, sequence of numbers, number), a str, or None when absent."""
    if node is None or node.empty() or node.isNone():
        return None
    if node.isString():
        return node.string()
    if node.isInt() or node.isReal():
        return np.array(node.real())
    if node.isSeq():
        items = [_fs_value(node.at(i)) for i in range(node.size())]
        if all(isinstance(v, str) for v in items):
            return items
        try:
            return np.asarray(items, dtype=float)
        except (TypeError, ValueError):
            return None
    if node.isMap():
        m = fs_matrix(node)
        return None if m is None else np.asarray(m, dtype=float)
    return None


_MATRIX_KEYS = ("rows", "cols", "dt", "data")
_MATRIX_MAX_ELEMENTS = 1 << 16  # far more than any camera matrix, distortion or pose


def fs_matrix(node):
    """The matrix of an `!!opencv-matrix` map (rows, cols, dt, data), read here from its numbers; None for any other
    map. Not FileNode.mat(): on a map whose dt or sizes do not match its data it writes past its buffer (a heap
    corruption that aborts the process later), where this raises an InputError."""
    if not node.isMap() or any(node.getNode(k).empty() for k in _MATRIX_KEYS):
        return None
    rows, cols, dt, data = (node.getNode(k) for k in _MATRIX_KEYS)
    name = node.name() or "matrix"
    if not (rows.isInt() and cols.isInt() and rows.real() >= 0 and cols.real() >= 0):
        raise InputError(f"opencv-matrix {name!r}: rows and cols must be whole numbers >= 0")
    n_rows, n_cols = int(rows.real()), int(cols.real())
    if not (dt.isString() and len(dt.string()) == 1 and dt.string() in "ucwsifdh"):
        raise InputError(f"opencv-matrix {name!r}: dt must be one single-channel type of u, c, w, s, i, f, d, h "
                         f"(camnet reads single-channel matrices), found {dt.string() if dt.isString() else '?'!r}")
    if n_rows * n_cols > _MATRIX_MAX_ELEMENTS or not data.isSeq() or data.size() != n_rows * n_cols:
        raise InputError(f"opencv-matrix {name!r}: data must hold rows x cols = {n_rows} x {n_cols} numbers, found "
                         f"{data.size() if data.isSeq() else 'no list'}")
    items = [data.at(i) for i in range(data.size())]
    if not all(v.isInt() or v.isReal() for v in items):
        raise InputError(f"opencv-matrix {name!r}: data must be numbers")
    return np.array([v.real() for v in items], dtype=float).reshape(n_rows, n_cols)


def _first(node, names: tuple[str, ...], suffix: str = ""):
    for n in names:
        v = _fs_value(node.getNode(n + suffix))
        if v is not None:
            return n + suffix, v
    return None, None


_K_KEYS = ("camera_matrix", "K", "cameraMatrix", "intrinsic_matrix")
_DIST_KEYS = ("distortion_coefficients", "dist", "D", "distCoeffs", "dist_coeffs")
_R_KEYS = ("R_camera_world", "R", "rvec", "Rot", "rotation")
_T_KEYS = ("t_camera_world", "T", "t", "tvec", "translation")


def _opencv_camera(get, where: str) -> tuple[CameraPose | None, PinholeCamera | None]:
    """One camera from a lookup `get(names) -> (key, value)` over its FileStorage keys."""
    intr = None
    k_key, K = get(_K_KEYS)
    if K is not None:
        _, dist = get(_DIST_KEYS)
        _, w = get(("image_width", "width", "W"))
        _, h = get(("image_height", "height", "H"))
        if w is None or h is None:
            _, size = get(("image_size", "size", "imageSize"))
            if size is not None and np.size(size) == 2:
                w, h = np.ravel(size)
        if w is not None and h is not None:
            w, h = (np.ravel(v)[:1] for v in (w, h))
            if not all(v.size == 1 and np.issubdtype(v.dtype, np.number) for v in (w, h)):
                raise InputError(f"image width and height must be numbers, found {w.tolist()} and {h.tolist()}",
                                 where=where)
            intr = camera_from_matrix(K, dist, float(w[0]), float(h[0]), where=where, k_name=k_key,
                                      dist_name="distortion")
    _, R_wc = get(("R_world_camera",))
    _, t_wc = get(("t_world_camera",))
    if R_wc is not None and t_wc is not None:  # camnet's own file: the pose as camnet stores it
        R_wc = _array(R_wc, "R_world_camera", (3, 3), where=where)
        check_rotation(R_wc, "R_world_camera", where=where)
        return CameraPose(R_wc, _array(t_wc, "t_world_camera", (3,), where=where)), intr
    r_key, R = get(_R_KEYS)
    t_key, t = get(_T_KEYS)
    if R is None and t is None:
        return None, intr
    if R is None or t is None:
        have, lack = (r_key, "T (or t, tvec, t_camera_world)") if t is None else (t_key, "R (or rvec, R_camera_world)")
        raise InputError(f"has {have} but no {lack}; a pose needs both (x_cam = R x_world + T)", where=where)
    R = np.asarray(R, dtype=float)
    R_cam_world = so3.exp(_array(R, r_key, (3,), where=where)) if R.size == 3 else _array(R, r_key, (3, 3),
                                                                                           where=where)
    return _pose_from_cam_world(R_cam_world, _array(t, t_key, (3,), where=where), where=where, name=r_key), intr


def read_opencv_yaml(path: str | Path) -> Foreign:
    """camnet's OpenCV export, or a plain FileStorage: one map per camera (its name is the camera id, less a
    `camera_` prefix) with a camera matrix, distortion, R (3x3) or rvec, T and the image size; or EasyMocap's flat
    layout, a `names` list with `K_<name>`, `dist_<name>`, `R_<name>` (Rodrigues) or `Rot_<name>`, `T_<name>`."""
    import cv2

    path = Path(path)
    if not path.is_file():
        raise InputError("calibration file not found", where=str(path))
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as e:  # a parse error arrives as a SystemError wrapping cv2.error
        cause = e.__cause__ if isinstance(e, SystemError) and e.__cause__ is not None else e
        msg = str(cause).strip().splitlines()[-1].strip() if str(cause).strip() else "parse error"
        raise InputError(f"not an OpenCV FileStorage file ({msg})", where=str(path)) from None
    if not fs.isOpened():
        raise InputError("not an OpenCV FileStorage file", where=str(path))
    try:
        root = fs.root()
        keys = list(root.keys())
        poses: dict[str, CameraPose] = {}
        intr: dict[str, PinholeCamera] = {}
        names = _fs_value(root.getNode("names"))
        if isinstance(names, list):  # EasyMocap's flat layout
            for name in names:
                cid = str(name)

                def get(options, _n=cid):
                    return _first(root, tuple(f"{o}_" for o in options), _n)

                pose, k = _opencv_camera(get, f"{path}: {cid}")
                if pose is not None:
                    poses[cid] = pose
                if k is not None:
                    intr[cid] = k
        else:
            ids_text = _fs_value(root.getNode("camera_ids"))
            if isinstance(ids_text, str):  # camnet's own export lists its cameras
                maps = [(f"camera_{cid}", cid) for cid in ids_text.split(",") if cid]
            else:
                maps = [(k, k.removeprefix("camera_")) for k in keys if root.getNode(k).isMap()
                        and fs_matrix(root.getNode(k)) is None]
            for key, cid in maps:
                node = root.getNode(key)
                if node.empty():
                    raise InputError(f"camera_ids lists {cid!r} but there is no map {key!r}", where=str(path))

                def get(options, _node=node):
                    return _first(_node, options)

                pose, k = _opencv_camera(get, f"{path}: {key}")
                if pose is not None:
                    poses[cid] = pose
                if k is not None:
                    intr[cid] = k
        if not poses:
            raise InputError("no camera pose found: expected one map per camera with R (or rvec) and T "
                             "(x_cam = R x_world + T), or camnet's camera_<id> maps, or EasyMocap's names with "
                             "R_<name>/Rot_<name> and T_<name>", where=str(path))
        ref = _fs_value(root.getNode("reference_camera"))
        wand = _fs_value(root.getNode("wand_length_m"))
        camnet_own = isinstance(_fs_value(root.getNode("format")), str)
    except InputError as e:
        if e.where is None:  # a malformed matrix, named by its key
            raise InputError(str(e), where=str(path)) from None
        raise
    except cv2.error as e:  # a node of another kind than its place needs (a list where a map must be)
        msg = str(e).strip().splitlines()[-1].strip() if str(e).strip() else "unexpected node"
        raise InputError(f"not an OpenCV calibration ({msg})", where=str(path)) from None
    except UnicodeDecodeError as e:  # OpenCV hands key and string bytes to Python as UTF-8
        raise InputError(f"not a UTF-8 text file ({e.reason} at byte {e.start})", where=str(path)) from None
    finally:
        fs.release()
    cal = Calibration(_reference(poses, ref), float(wand) if isinstance(wand, np.ndarray) else math.nan, poses)
    return Foreign(cal, intr, "opencv", unit_known=camnet_own)


# --------------------------------------------------------------------------------------------
# COLMAP text
# --------------------------------------------------------------------------------------------
def write_colmap_text(cal: Calibration, intr: dict[str, PinholeCamera], out_dir: Path) -> list[Path]:
    """COLMAP's text model (cameras.txt, images.txt, empty points3D.txt). COLMAP stores world→camera:
    QW QX QY QZ = R_camera_world, TX TY TZ = t_camera_world. OPENCV model (fx fy cx cy k1 k2 p1 p2), or
    FULL_OPENCV when k3 ≠ 0. Image names are `<camera id>.png` (camnet has no images of its own)."""
    _need_intrinsics(cal, intr, "COLMAP text")
    out_dir = Path(out_dir)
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
        R_cw, t_cw = _cam_world(cal.cameras[cid])
        q = so3.matrix_to_quat(R_cw)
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


# --------------------------------------------------------------------------------------------
# Any of them
# --------------------------------------------------------------------------------------------
def read_any_calibration(path: str | Path) -> Foreign:
    """A calibration in any format camnet reads, chosen by the file's suffix: .json (camnet.calibration/1, no
    intrinsics), .toml (anipose / Pose2Sim), .yaml/.yml/.xml (OpenCV FileStorage)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".json":
        return Foreign(read_calibration(path), {}, "camnet")
    if suffix == ".toml":
        return read_anipose_toml(path)
    if suffix in OPENCV_SUFFIXES:
        return read_opencv_yaml(path)
    raise InputError(f"unknown calibration format {suffix or '(no suffix)'!r}; expected .json (camnet), .toml "
                     "(anipose / Pose2Sim) or .yaml/.yml/.xml (OpenCV FileStorage)", where=str(path))
