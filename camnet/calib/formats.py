"""The shared file formats (docs/formats.md): observations CSV, intrinsics JSON, calibration JSON,
ground-truth JSON. Readers give errors that name the file, the line and the problem."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from camnet.errors import InputError
from camnet.geometry.camera import PinholeCamera

OBSERVATIONS_HEADER = ["camera_id", "timestamp", "u1", "v1", "u2", "v2"]
CALIBRATION_FORMAT = "camnet.calibration/1"
GROUND_TRUTH_FORMAT = "camnet.ground_truth/1"


def camera_sort_key(camera_id: str) -> tuple:
    """Integers sort numerically and before strings, so '2' < '10' and the reference is well defined."""
    s = str(camera_id)
    try:
        return (0, int(s), s)
    except ValueError:
        return (1, 0, s)


def sorted_ids(ids) -> list[str]:
    return sorted({str(i) for i in ids}, key=camera_sort_key)


# --------------------------------------------------------------------------------------------
# Observations
# --------------------------------------------------------------------------------------------
@dataclass
class Observations:
    """One row per camera per frame. uv1/uv2 are NaN where that LED was not seen.

    `line` keeps each row's line number in the file (1-based, header = 1) for messages.
    """

    camera_id: np.ndarray  # (n,) str
    timestamp: np.ndarray  # (n,) float seconds, shared clock
    uv1: np.ndarray  # (n, 2) distorted pixels
    uv2: np.ndarray  # (n, 2)
    line: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.timestamp)

    @property
    def camera_ids(self) -> list[str]:
        return sorted_ids(self.camera_id)

    def subset(self, mask: np.ndarray) -> Observations:
        return Observations(self.camera_id[mask], self.timestamp[mask], self.uv1[mask], self.uv2[mask],
                            None if self.line is None else self.line[mask])

    def sorted_by_time(self) -> Observations:
        order = np.lexsort((self.camera_id, self.timestamp))
        return self.subset(order)

    def wand_frames(self) -> dict[str, dict[int, np.ndarray]]:
        """The sightings with both LEDs, per camera and capture time in ms: {camera: {t_ms: (2, 2) [LED1, LED2]}}."""
        out: dict[str, dict[int, np.ndarray]] = {c: {} for c in self.camera_ids}
        ok = np.isfinite(self.uv1).all(axis=1) & np.isfinite(self.uv2).all(axis=1)
        for c, t, a, b in zip(self.camera_id[ok], self.timestamp[ok], self.uv1[ok], self.uv2[ok], strict=True):
            out[str(c)][round(t * 1000)] = np.stack([a, b])
        return out


def _parse_float(text: str, *, path: Path, line: int, column: str, allow_empty: bool) -> float:
    text = text.strip()
    if text == "":
        if allow_empty:
            return math.nan
        raise InputError(f"column '{column}' is empty; a number is required", where=f"{path}:{line}")
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"column '{column}' is not a number: {text!r}", where=f"{path}:{line}") from None
    if not math.isfinite(value):
        raise InputError(f"column '{column}' is not finite: {text!r}", where=f"{path}:{line}")
    return value


class _CsvRows:
    """csv.reader whose csv.Error (a bare carriage return inside a cell, a NUL) is an InputError with the line."""

    def __init__(self, reader, path: Path) -> None:
        self.reader, self.path = reader, path

    def __iter__(self):
        return self

    def __next__(self) -> list[str]:
        try:
            return next(self.reader)
        except csv.Error as e:
            raise InputError(f"not a CSV row: {e}", where=f"{self.path}:{self.reader.line_num}") from None

    @property
    def line_num(self) -> int:
        return self.reader.line_num


def read_observations(path: str | Path) -> Observations:
    path = Path(path)
    if not path.is_file():
        raise InputError("observations file not found", where=str(path))
    cams: list[str] = []
    ts: list[float] = []
    rows_uv: list[tuple[float, float, float, float]] = []
    lines: list[int] = []
    try:
        with path.open(newline="", encoding="utf-8") as f:
            text = f.read()
    except UnicodeDecodeError as e:
        raise InputError(f"not a UTF-8 text file ({e.reason} at byte {e.start})", where=str(path)) from None
    with io.StringIO(text) as f:
        reader = _CsvRows(csv.reader(f), path)
        try:
            header = next(reader)
        except StopIteration:
            raise InputError(f"file is empty; expected the header {','.join(OBSERVATIONS_HEADER)}",
                             where=f"{path}:1") from None
        header = [h.strip() for h in header]
        missing = [h for h in OBSERVATIONS_HEADER if h not in header]
        if missing:
            raise InputError(
                f"missing column(s) {', '.join(missing)}; expected the header "
                f"{','.join(OBSERVATIONS_HEADER)}, found {','.join(header)}",
                where=f"{path}:1",
            )
        idx = [header.index(h) for h in OBSERVATIONS_HEADER]
        for row in reader:
            lineno = reader.line_num  # the physical line, also when a quoted cell spans lines
            if not row or all(c.strip() == "" for c in row):
                continue
            # too many cells is as wrong as too few: the values no longer line up with the header
            if len(row) != len(header):
                raise InputError(f"expected {len(header)} columns ({','.join(header)}), found {len(row)}",
                                 where=f"{path}:{lineno}")
            cam = row[idx[0]].strip()
            if cam == "":
                raise InputError("column 'camera_id' is empty", where=f"{path}:{lineno}")
            t = _parse_float(row[idx[1]], path=path, line=lineno, column="timestamp", allow_empty=False)
            vals = [
                _parse_float(row[i], path=path, line=lineno, column=name, allow_empty=True)
                for i, name in zip(idx[2:], OBSERVATIONS_HEADER[2:], strict=True)
            ]
            for a, b, name in ((vals[0], vals[1], "u1,v1"), (vals[2], vals[3], "u2,v2")):
                if math.isnan(a) != math.isnan(b):
                    raise InputError(f"LED '{name}' has one coordinate but not the other",
                                     where=f"{path}:{lineno}")
            if all(math.isnan(v) for v in vals):
                raise InputError("row has neither LED; omit rows where no LED was seen",
                                 where=f"{path}:{lineno}")
            cams.append(cam)
            ts.append(t)
            rows_uv.append(tuple(vals))
            lines.append(lineno)
    if not cams:
        raise InputError("no observation rows after the header", where=str(path))
    uv = np.asarray(rows_uv, dtype=float)
    return Observations(np.asarray(cams, dtype=object), np.asarray(ts), uv[:, :2].copy(), uv[:, 2:].copy(),
                        np.asarray(lines))


def write_observations(path: str | Path, obs: Observations) -> None:
    def cell(x: float) -> str:
        return "" if math.isnan(x) else f"{x:.4f}"

    o = obs.sorted_by_time()
    for cam in set(map(str, o.camera_id)):
        if cam != cam.strip() or cam == "" or any(ch in cam for ch in ',"\r\n'):
            raise InputError(f"camera id {cam!r} cannot be written to a CSV cell (empty, padded, or has , \" "
                             "or a newline)", where=str(path))
    with _AtomicText(path) as f:
        f.write(",".join(OBSERVATIONS_HEADER) + "\n")
        for cam, t, a, b in zip(o.camera_id, o.timestamp, o.uv1, o.uv2, strict=True):
            f.write(f"{cam},{t:.6f},{cell(a[0])},{cell(a[1])},{cell(b[0])},{cell(b[1])}\n")


def group_frames(timestamps: np.ndarray, tolerance_s: float) -> np.ndarray:
    """Frame index per row: rows whose timestamps lie within `tolerance_s` of the previous one join it."""
    timestamps = np.asarray(timestamps, dtype=float)
    order = np.argsort(timestamps, kind="stable")
    ts = timestamps[order]
    new = np.ones(len(ts), dtype=bool)
    new[1:] = np.diff(ts) > tolerance_s
    frame_sorted = np.cumsum(new) - 1
    out = np.empty(len(ts), dtype=np.int64)
    out[order] = frame_sorted
    return out


# --------------------------------------------------------------------------------------------
# Intrinsics
# --------------------------------------------------------------------------------------------
def _load_json(path: Path, what: str) -> Any:
    if not path.is_file():
        raise InputError(f"{what} file not found", where=str(path))
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise InputError(f"not valid JSON: {e.msg} (column {e.colno})", where=f"{path}:{e.lineno}") from None
    except UnicodeDecodeError as e:
        raise InputError(f"not a UTF-8 text file ({e.reason} at byte {e.start})", where=str(path)) from None
    except ValueError as e:  # an integer past Python's digit limit for str -> int
        raise InputError(f"not readable JSON: {e}", where=str(path)) from None


def _finite(x: float) -> bool:
    """math.isfinite without its OverflowError on an integer beyond the float range (JSON allows any size)."""
    return abs(x) < 2**1023 if isinstance(x, int) else math.isfinite(x)


# the intrinsics the central wand solve can estimate (the "estimate" key of an intrinsics entry)
ESTIMABLE_INTRINSICS = ("focal", "principal_point", "k1")


def parse_intrinsics_entry(entry: Any, *, where: str) -> PinholeCamera:
    return parse_intrinsics_entry_marked(entry, where=where)[0]


def parse_intrinsics_entry_marked(entry: Any, *, where: str) -> tuple[PinholeCamera, tuple[str, ...]]:
    """The camera and what the entry asks the wand solve to estimate: its "estimate" list, with "focal" implied
    when the entry gives "fov_deg" (a horizontal field of view) in place of fx and fy."""
    if not isinstance(entry, dict):
        raise InputError("expected an object with width, height, fx, fy, cx, cy, dist", where=where)
    estimate = entry.get("estimate", [])
    if not (isinstance(estimate, list) and all(isinstance(e, str) and e in ESTIMABLE_INTRINSICS for e in estimate)):
        raise InputError(f"'estimate' must be a list of {', '.join(map(repr, ESTIMABLE_INTRINSICS))}, found "
                         f"{estimate!r}", where=where)
    entry = dict(entry)
    if "fov_deg" in entry:
        fov = entry["fov_deg"]
        if not isinstance(fov, (int, float)) or isinstance(fov, bool) or not 0 < fov < 180:  # NaN fails too
            raise InputError(f"'fov_deg' must be a number in (0, 180) degrees, found {fov!r}", where=where)
        if "fx" in entry or "fy" in entry:
            raise InputError("give 'fov_deg' (focal length unknown) or 'fx' and 'fy', not both", where=where)
        for key in ("width", "height"):
            if not isinstance(entry.get(key), (int, float)) or isinstance(entry.get(key), bool):
                raise InputError(f"missing key '{key}' (a number of pixels)", where=where)
            if not (_finite(entry[key]) and 0 < entry[key] < 2**31):
                raise InputError(f"'{key}' must be a number of pixels in 1..2^31, found {entry[key]!r:.60}",
                                 where=where)
        f = 0.5 * entry["width"] / math.tan(math.radians(0.5 * fov))
        entry.update(fx=f, fy=f)
        entry.setdefault("cx", 0.5 * (entry["width"] - 1))
        entry.setdefault("cy", 0.5 * (entry["height"] - 1))
        if "focal" not in estimate:
            estimate = ["focal", *estimate]
    vals = {}
    for key in ("width", "height", "fx", "fy", "cx", "cy"):
        if key not in entry:
            raise InputError(f"missing key '{key}'", where=where)
        v = entry[key]
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not _finite(v):
            raise InputError(f"'{key}' must be a number (finite), found {v!r:.60}", where=where)
        vals[key] = v
    for key in ("width", "height", "fx", "fy"):
        if vals[key] <= 0:
            raise InputError(f"'{key}' must be > 0, found {vals[key]!r}", where=where)
    for key in ("width", "height"):
        if vals[key] != int(vals[key]):
            raise InputError(f"'{key}' must be a whole number of pixels, found {vals[key]!r}", where=where)
    dist = entry.get("dist", [0.0] * 5)
    if (not isinstance(dist, list) or len(dist) not in (4, 5, 0)
            or not all(isinstance(d, (int, float)) and not isinstance(d, bool) and _finite(d)
                       for d in dist)):
        raise InputError(f"'dist' must be a list of 5 finite numbers [k1, k2, p1, p2, k3] (or 4, or empty), "
                         f"found {dist!r}", where=where)
    dist = [float(d) for d in dist] + [0.0] * (5 - len(dist))
    cam = PinholeCamera(int(vals["width"]), int(vals["height"]), float(vals["fx"]), float(vals["fy"]),
                        float(vals["cx"]), float(vals["cy"]), tuple(dist))
    return cam, tuple(e for e in ESTIMABLE_INTRINSICS if e in estimate)


def read_intrinsics(path: str | Path) -> dict[str, PinholeCamera]:
    return read_intrinsics_marked(path)[0]


def read_intrinsics_marked(path: str | Path) -> tuple[dict[str, PinholeCamera], dict[str, tuple[str, ...]]]:
    """The cameras, and for those whose entry asks for it, what the wand solve is to estimate."""
    path = Path(path)
    data = _load_json(path, "intrinsics")
    if not isinstance(data, dict) or not isinstance(data.get("cameras"), dict):
        raise InputError('expected {"cameras": {"<id>": {...}}} at the top level', where=str(path))
    out, marks = {}, {}
    for cam_id, entry in data["cameras"].items():
        cam, est = parse_intrinsics_entry_marked(entry, where=f"{path}: cameras.{cam_id}")
        out[str(cam_id)] = cam
        if est:
            marks[str(cam_id)] = est
    if not out:
        raise InputError("'cameras' is empty", where=str(path))
    return out, marks


def write_intrinsics(path: str | Path, cameras: dict[str, PinholeCamera],
                     estimate: dict[str, tuple[str, ...]] | None = None) -> None:
    """`estimate`: camera id -> the intrinsics its entry marks for the wand solve to estimate (key "estimate")."""
    data = {"cameras": {cid: {**cameras[cid].to_dict(), **({"estimate": list(estimate[cid])}
                                                           if estimate and estimate.get(cid) else {})}
                        for cid in sorted_ids(cameras)}}
    _atomic_write_json(path, data)


# --------------------------------------------------------------------------------------------
# Calibration and ground truth
# --------------------------------------------------------------------------------------------
@dataclass
class CameraPose:
    R_world_camera: np.ndarray
    t_world_camera: np.ndarray
    covariance: np.ndarray | None = None  # 6×6 [centre, rotation], world axes (docs/conventions.md)
    extra: dict | None = None

    @property
    def T_world_camera(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.R_world_camera
        T[:3, 3] = self.t_world_camera
        return T


@dataclass
class Calibration:
    reference_camera: str
    wand_length_m: float
    cameras: dict[str, CameraPose]
    uncalibrated: dict[str, str] | None = None  # camera -> reason
    summary: dict | None = None
    # how the world frame was set (`camnet calibrate frame`, camnet/calib/world_frame.py): method, T_world_calib
    # (the solve's frame, the reference camera's, to the world), the figures of its fit; None: the solve's frame
    world_frame: dict | None = None


def write_calibration(path: str | Path, calib: Calibration) -> None:
    cams = {}
    for cid in sorted_ids(calib.cameras):
        c = calib.cameras[cid]
        entry: dict[str, Any] = {
            "R_world_camera": np.asarray(c.R_world_camera).tolist(),
            "t_world_camera": np.asarray(c.t_world_camera).tolist(),
        }
        if c.covariance is not None:
            entry["covariance"] = np.asarray(c.covariance).tolist()
        if c.extra:
            entry.update(c.extra)
        cams[cid] = entry
    data: dict[str, Any] = {
        "format": CALIBRATION_FORMAT,
        "reference_camera": calib.reference_camera,
        "wand_length_m": calib.wand_length_m,
        "covariance_convention": "6x6 over [camera centre (m), rotation (rad)] in world axes; "
                                 "t = t_mean + dt, R = exp(dtheta^) R_mean",
        "cameras": cams,
    }
    if calib.uncalibrated:
        data["uncalibrated"] = {cid: calib.uncalibrated[cid] for cid in sorted_ids(calib.uncalibrated)}
    if calib.summary:
        data["summary"] = calib.summary
    if calib.world_frame:
        data["world_frame"] = calib.world_frame
    _atomic_write_json(path, data)


def check_rotation(R: np.ndarray, name: str, *, where: str) -> None:
    """A proper rotation (det 1, orthonormal to 1e-3) of finite numbers, or an InputError naming `name`."""
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise InputError(f"{name} must be a 3x3 matrix of finite numbers, found shape {R.shape}", where=where)
    if np.abs(R).max() > 1.0 + 1e-3:  # no rotation has such an entry; and R^T R of huge ones overflows
        raise InputError(f"{name} is not a rotation matrix (an entry of magnitude {np.abs(R).max():.6g}, expected "
                         "<= 1)", where=where)
    orth_err = float(np.abs(R.T @ R - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if abs(det - 1.0) > 1e-3 or orth_err > 1e-3:
        raise InputError(f"{name} is not a rotation matrix (det {det:.6g}, expected 1; "
                         f"max |RᵀR - I| {orth_err:.3g}, expected < 1e-3)", where=where)


def _read_pose(entry: Any, *, where: str, need_cov: bool = False) -> CameraPose:
    if not isinstance(entry, dict):
        raise InputError("expected an object with R_world_camera and t_world_camera", where=where)
    try:
        R = np.asarray(entry["R_world_camera"], dtype=float)
        t = np.asarray(entry["t_world_camera"], dtype=float)
    except KeyError as e:
        raise InputError(f"missing key {e.args[0]!r}", where=where) from None
    except (TypeError, ValueError, OverflowError):
        raise InputError("R_world_camera / t_world_camera must be arrays of finite numbers", where=where) from None
    if R.shape != (3, 3) or t.shape != (3,):
        raise InputError(f"R_world_camera must be 3x3 and t_world_camera 3, found {R.shape} and {t.shape}",
                         where=where)
    # NaN compares False with everything: check finiteness first or a NaN matrix passes the rotation test
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise InputError("R_world_camera / t_world_camera contain non-finite values", where=where)
    check_rotation(R, "R_world_camera", where=where)
    cov = None
    if "covariance" in entry:
        try:
            cov = np.asarray(entry["covariance"], dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise InputError("covariance must be a 6x6 array of finite numbers", where=where) from None
        if cov.shape != (6, 6):
            raise InputError(f"covariance must be 6x6, found {cov.shape}", where=where)
        if not np.all(np.isfinite(cov)) or np.abs(cov - cov.T).max() > 1e-9 * max(1.0, np.abs(cov).max()):
            raise InputError("covariance must be finite and symmetric", where=where)
    elif need_cov:
        raise InputError("missing key 'covariance'", where=where)
    extra = {k: v for k, v in entry.items() if k not in ("R_world_camera", "t_world_camera", "covariance")}
    return CameraPose(R, t, cov, extra or None)


def read_calibration(path: str | Path) -> Calibration:
    path = Path(path)
    data = _load_json(path, "calibration")
    if not isinstance(data, dict) or not isinstance(data.get("cameras"), dict):
        raise InputError('expected {"format": ..., "cameras": {...}}', where=str(path))
    fmt = data.get("format")
    if fmt not in (CALIBRATION_FORMAT, GROUND_TRUTH_FORMAT):
        raise InputError(f"unknown format {fmt!r}; expected {CALIBRATION_FORMAT!r}", where=str(path))
    cams = {str(k): _read_pose(v, where=f"{path}: cameras.{k}") for k, v in data["cameras"].items()}
    ref = str(data.get("reference_camera", sorted_ids(cams)[0] if cams else ""))
    wand = data.get("wand_length_m", math.nan)
    if isinstance(wand, bool) or not isinstance(wand, (int, float)) or (isinstance(wand, int) and not _finite(wand)):
        raise InputError(f"'wand_length_m' must be a number, found {wand!r:.60}", where=str(path))
    world_frame = data.get("world_frame")
    if world_frame is not None:
        _check_world_frame(world_frame, where=f"{path}: world_frame")
    return Calibration(ref, float(wand), cams,
                       data.get("uncalibrated"), data.get("summary"), world_frame)


def _check_world_frame(block: Any, *, where: str) -> None:
    """`world_frame` is an object whose `T_world_calib` is a 4×4 rigid transform (rotation, translation, last row
    0 0 0 1)."""
    if not isinstance(block, dict) or "T_world_calib" not in block:
        raise InputError("expected an object with 'T_world_calib' (4x4) and 'method'", where=where)
    try:
        T = np.asarray(block["T_world_calib"], dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise InputError("T_world_calib must be a 4x4 array of finite numbers", where=where) from None
    if T.shape != (4, 4) or not np.all(np.isfinite(T)) or np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9:
        raise InputError(f"T_world_calib must be a finite 4x4 rigid transform with last row 0 0 0 1, found "
                         f"shape {T.shape}", where=where)
    check_rotation(T[:3, :3], "T_world_calib[:3, :3]", where=where)


def write_ground_truth(path: str | Path, *, cameras: dict[str, tuple[np.ndarray, np.ndarray]],
                       wand_length_m: float, scenario: dict, extra: dict | None = None) -> None:
    ids = sorted_ids(cameras)
    data: dict[str, Any] = {
        "format": GROUND_TRUTH_FORMAT,
        "frame": "scenario world (z up); camnet scores in the reference camera's frame",
        "reference_camera": ids[0],
        "wand_length_m": wand_length_m,
        "scenario": scenario,
        "cameras": {
            cid: {"R_world_camera": np.asarray(cameras[cid][0]).tolist(),
                  "t_world_camera": np.asarray(cameras[cid][1]).tolist()}
            for cid in ids
        },
    }
    if extra:
        data.update(extra)
    _atomic_write_json(path, data)


def read_ground_truth(path: str | Path) -> Calibration:
    return read_calibration(path)


# --------------------------------------------------------------------------------------------
# Atomic writes: a crash never leaves a half-written file behind.
# --------------------------------------------------------------------------------------------
class _AtomicText:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def __enter__(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, self.tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", dir=self.path.parent)
        self.f = os.fdopen(fd, "w", newline="")
        return self.f

    def __exit__(self, exc_type, exc, tb):
        self.f.flush()
        os.fsync(self.f.fileno())  # the content is on disk before the name points at it
        self.f.close()
        if exc_type is None:
            os.replace(self.tmp, self.path)
            fsync_dir(self.path.parent)  # and the rename itself, so a power cut keeps the old file or the new
        else:
            os.unlink(self.tmp)
        return False


def fsync_dir(path: str | Path) -> None:
    """Make a directory's entries (a rename into it) durable; a no-op where directories cannot be opened."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some filesystems refuse fsync on a directory: the rename is as durable as they make it
    finally:
        os.close(fd)


def atomic_leftovers(path: str | Path) -> list[Path]:
    """The temporary files an atomic write of `path` leaves when the process is killed inside it."""
    p = Path(path)
    return sorted(p.parent.glob(f".{p.name}.*")) if p.parent.is_dir() else []


def _atomic_write_json(path: str | Path, data: Any) -> None:
    with _AtomicText(path) as f:
        json.dump(data, f, indent=1)
        f.write("\n")


def atomic_write_json(path: str | Path, data: Any) -> None:
    _atomic_write_json(path, data)


def atomic_text(path: str | Path) -> _AtomicText:
    """A text file opened for writing that appears at `path` only when the `with` block ends without error."""
    return _AtomicText(path)
