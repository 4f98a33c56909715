"""Intrinsics: calibrate from views of a chessboard or ChArUco board (OpenCV), or import other tools' files.

Imports: OpenCV FileStorage YAML/XML (`camera_matrix`, `distortion_coefficients`, `image_width`,
`image_height`, as written by OpenCV's calibration sample) and ROS `camera_info` YAML (`camera_matrix.data`,
`distortion_coefficients.data`, `distortion_model: plumb_bob`). Both are read with cv2.FileStorage (no
YAML package needed). Output: camnet's intrinsics JSON (camnet.calib.formats.write_intrinsics).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from camnet.errors import CalibrationError, InputError
from camnet.geometry.camera import PinholeCamera


@dataclass(frozen=True)
class BoardSpec:
    pattern: str = "chessboard"  # chessboard | charuco
    cols: int = 9  # chessboard: inner corners per row; charuco: squares per row
    rows: int = 6
    square_m: float = 0.03
    marker_m: float | None = None  # charuco marker side (default 0.7 × square)
    dictionary: str = "DICT_5X5_100"

    def validate(self) -> None:
        if self.pattern not in ("chessboard", "charuco"):
            raise InputError(f"board pattern must be chessboard or charuco, found {self.pattern!r}", where="--board")
        if self.cols < 3 or self.rows < 3 or self.square_m <= 0:
            raise InputError(f"board needs cols, rows ≥ 3 and square > 0, found {self.cols}x{self.rows}, "
                             f"{self.square_m} m", where="--board")


def charuco(spec: BoardSpec):
    import cv2

    d = getattr(cv2.aruco, spec.dictionary, None)
    if d is None:
        raise InputError(f"unknown ArUco dictionary {spec.dictionary!r} (e.g. DICT_4X4_50, DICT_5X5_100)",
                         where="--dictionary")
    return cv2.aruco.CharucoBoard((spec.cols, spec.rows), spec.square_m, spec.marker_m or 0.7 * spec.square_m,
                                  cv2.aruco.getPredefinedDictionary(d))


class BoardFinder:
    def __init__(self, spec: BoardSpec) -> None:
        import cv2

        spec.validate()
        self.spec = spec
        if spec.pattern == "charuco":
            self._board = charuco(spec)
            self._det = cv2.aruco.CharucoDetector(self._board)
        else:
            gx, gy = np.meshgrid(np.arange(spec.cols), np.arange(spec.rows))
            self._obj = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1).astype(np.float32) \
                * np.float32(spec.square_m)

    def find(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(object points (n, 3) m, image points (n, 2) px) of the board in a BGR or grey image, or None."""
        import cv2

        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        if self.spec.pattern == "chessboard":
            ok, corners = cv2.findChessboardCornersSB(gray, (self.spec.cols, self.spec.rows),
                                                      cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE
                                                      | cv2.CALIB_CB_ACCURACY)
            if not ok:
                return None
            return self._obj.copy(), corners.reshape(-1, 2).astype(np.float32)
        corners, ids, _, _ = self._det.detectBoard(gray)
        if ids is None or len(ids) < 6:
            return None
        obj, img = self._board.matchImagePoints(corners, ids)
        return obj.reshape(-1, 3).astype(np.float32), img.reshape(-1, 2).astype(np.float32)


@dataclass
class CalibrationResult:
    camera: PinholeCamera
    rms_px: float
    per_view_rms_px: list[float]
    views: int
    frames_seen: int
    std_fx_px: float = math.nan
    notes: list[str] = field(default_factory=list)


def calibrate_views(views: list[tuple[np.ndarray, np.ndarray]], size: tuple[int, int], *,
                    fix_k3: bool = True) -> CalibrationResult:
    """OpenCV calibrateCamera on (object, image) point sets; 5-coefficient model (k3 fixed to 0 by default:
    k3 is rarely observable from a board and then only adds noise)."""
    import cv2

    if len(views) < 4:
        raise CalibrationError(f"intrinsics need at least 4 board views with the board found; got {len(views)}")
    obj = [v[0] for v in views]
    img = [v[1] for v in views]
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    out = cv2.calibrateCameraExtended(obj, img, size, None, None, flags=flags)
    rms, K, dist, _, _, std_intr, _, per_view = out
    d = [float(x) for x in np.ravel(dist)[:5]] + [0.0] * max(0, 5 - np.ravel(dist).size)
    cam = PinholeCamera(int(size[0]), int(size[1]), float(K[0, 0]), float(K[1, 1]), float(K[0, 2]),
                        float(K[1, 2]), tuple(d[:5]))
    return CalibrationResult(cam, float(rms), [float(x) for x in np.ravel(per_view)], len(views), len(views),
                             float(np.ravel(std_intr)[0]))


def collect_views(frames: Iterable[np.ndarray], finder: BoardFinder, *, views_wanted: int = 25,
                  min_move_frac: float = 0.05) -> tuple[list[tuple[np.ndarray, np.ndarray]], tuple[int, int], int]:
    """Board views from a stream, skipping views too similar to one already kept (board centre moved less
    than min_move_frac of the image diagonal and its apparent size changed less than 10 %)."""
    kept: list[tuple[np.ndarray, np.ndarray]] = []
    sigs: list[tuple[float, float, float]] = []
    size = (0, 0)
    seen = 0
    for image in frames:
        seen += 1
        size = (int(image.shape[1]), int(image.shape[0]))
        found = finder.find(image)
        if found is None:
            continue
        pts = found[1]
        c = pts.mean(axis=0)
        spread = float(np.sqrt(np.linalg.det(np.cov(pts.T)) + 1e-9))
        diag = math.hypot(*size)
        if any(math.hypot(c[0] - s[0], c[1] - s[1]) < min_move_frac * diag and abs(spread / s[2] - 1) < 0.1
               for s in sigs):
            continue
        kept.append(found)
        sigs.append((float(c[0]), float(c[1]), spread))
        if len(kept) >= views_wanted:
            break
    return kept, size, seen


# ---- import ------------------------------------------------------------------------------------
def _read_storage(path: Path):
    import cv2

    if not path.is_file():
        raise InputError("file not found", where=str(path))
    text = path.read_text(errors="replace")
    if path.suffix.lower() in (".yaml", ".yml") and not text.lstrip().startswith("%YAML"):
        text = "%YAML:1.0\n---\n" + text  # ROS writes plain YAML; OpenCV's reader wants its header
    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except (cv2.error, SystemError) as e:  # a parse error surfaces as SystemError from the constructor
        raise InputError(f"not a YAML/XML file OpenCV can read: {str(e).strip().splitlines()[-1]}",
                         where=str(path)) from None
    if not fs.isOpened() or not fs.root().isMap():
        raise InputError("not a YAML/XML map OpenCV can read", where=str(path))
    return fs


def _numbers(node, *, where: str, key: str) -> list[float]:
    """The finite numbers of a list, a ROS {rows, cols, data} map or an !!opencv-matrix (read by
    `camnet.calib.interop.fs_matrix`, not FileNode.mat(), which fails or writes past its buffer on a bad map)."""
    from camnet.calib.interop import fs_matrix

    if node.empty() or node.isNone():
        raise InputError(f"missing key '{key}'", where=where)
    data = node.getNode("data") if node.isMap() else node
    if data.isSeq():
        items = [data.at(i) for i in range(data.size())]
        if not all(v.isInt() or v.isReal() for v in items):
            raise InputError(f"'{key}' must hold numbers only", where=where)
        values = [v.real() for v in items]
    else:
        try:
            m = fs_matrix(node)
        except InputError as e:
            raise InputError(str(e), where=where) from None
        if m is None:
            raise InputError(f"'{key}' is not a matrix or a list of numbers", where=where)
        values = [float(x) for x in np.ravel(m)]
    if not all(math.isfinite(v) for v in values):
        raise InputError(f"'{key}' has non-finite values", where=where)
    return values


def _pixels(fs, key: str, given: int | None, *, where: str) -> int:
    """An image size: the option's, else the file's (0 when absent, which asks for the option)."""
    if given:
        return given
    node = fs.getNode(key)
    if node.empty() or node.isNone():
        return 0
    v = node.real() if node.isInt() or node.isReal() else math.nan
    if not (math.isfinite(v) and 0 < v < 2**31 and v == int(v)):
        raise InputError(f"'{key}' must be a whole number of pixels > 0, found {node.string() or v!r}", where=where)
    return int(v)


def import_intrinsics(path: str | Path, *, width: int | None = None, height: int | None = None) -> PinholeCamera:
    """Read an OpenCV FileStorage or ROS camera_info file into a PinholeCamera (format detected by keys)."""
    path = Path(path)
    fs = _read_storage(path)
    where = str(path)
    K_key = "camera_matrix" if not fs.getNode("camera_matrix").empty() else "K"
    K = _numbers(fs.getNode(K_key), where=where, key="camera_matrix")
    if len(K) != 9:
        raise InputError(f"camera_matrix must have 9 numbers (3x3), found {len(K)}", where=where)
    dkey = next((k for k in ("distortion_coefficients", "dist_coeffs", "D") if not fs.getNode(k).empty()), None)
    dist = _numbers(fs.getNode(dkey), where=where, key=dkey) if dkey else [0.0] * 5
    model = fs.getNode("distortion_model")
    if not model.empty() and model.string() not in ("plumb_bob", "rational_polynomial", ""):
        raise InputError(f"distortion_model {model.string()!r} is not OpenCV's k1,k2,p1,p2,k3 (plumb_bob)",
                         where=where)
    if len(dist) > 5 and any(abs(x) > 0 for x in dist[5:]):
        raise InputError(f"only 5 distortion coefficients (k1, k2, p1, p2, k3) are supported; found {len(dist)} "
                         f"with non-zero k4..", where=where)
    if len(dist) < 4:
        raise InputError(f"distortion needs at least 4 coefficients (k1, k2, p1, p2), found {len(dist)}",
                         where=where)
    dist = (list(dist) + [0.0] * 5)[:5]
    w = _pixels(fs, "image_width", width, where=where)
    h = _pixels(fs, "image_height", height, where=where)
    if w <= 0 or h <= 0:
        raise InputError("image_width/image_height missing: give --width and --height", where=where)
    if K[0] <= 0 or K[4] <= 0:
        raise InputError(f"fx and fy must be > 0, found {K[0]}, {K[4]}", where=where)
    return PinholeCamera(w, h, float(K[0]), float(K[4]), float(K[2]), float(K[5]), tuple(float(x) for x in dist))
