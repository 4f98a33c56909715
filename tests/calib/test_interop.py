"""Other tools' calibration files: anipose / Pose2Sim TOML and OpenCV FileStorage written and read back, each export
read back by its tool's own reader (aniposelib, pycolmap, OpenCV FileStorage), files in the layouts those tools write
(hand-written fixtures), the Blender script run against a recording stand-in of
`bpy` and its cameras checked by Blender's own projection, and the errors of bad files."""

from __future__ import annotations

import json
import runpy
import sys
import tomllib
import types
from pathlib import Path

import numpy as np
import pytest

from camnet.calib.formats import Calibration, CameraPose, write_calibration, write_intrinsics
from camnet.calib.interop import read_anipose_toml, read_any_calibration, read_opencv_yaml
from camnet.errors import InputError
from camnet.export import write_export
from camnet.geometry import so3
from camnet.geometry.camera import PinholeCamera


def _network(n: int = 4, seed: int = 0) -> tuple[Calibration, dict[str, PinholeCamera]]:
    rng = np.random.default_rng(seed)
    cams, intr = {}, {}
    for i in range(n):
        cid = str(i)
        R = np.eye(3) if i == 0 else so3.exp(rng.normal(size=3) * 0.6)
        t = np.zeros(3) if i == 0 else rng.normal(size=3) * 2.0
        cams[cid] = CameraPose(R, t, None, None)
        fx = rng.uniform(450, 900)
        intr[cid] = PinholeCamera(640 + 64 * (i % 3), 480, fx, fx * rng.uniform(0.97, 1.03),
                                  330.0 + 5 * i, 235.0 - 3 * i,
                                  (rng.normal() * 0.1, rng.normal() * 0.01, 1e-4, -2e-4, 0.001 * (i % 2)))
    return Calibration("0", 0.6, cams, {"9": "not calibrated"}, {"residual_rms_px": 0.42}), intr


def _assert_same(cal_a: Calibration, cal_b: Calibration, tol: float) -> None:
    assert sorted(cal_a.cameras) == sorted(cal_b.cameras)
    for cid, a in cal_a.cameras.items():
        np.testing.assert_allclose(cal_b.cameras[cid].R_world_camera, a.R_world_camera, atol=tol)
        np.testing.assert_allclose(cal_b.cameras[cid].t_world_camera, a.t_world_camera, atol=tol)


# -- anipose / Pose2Sim -----------------------------------------------------------------------------
def test_anipose_toml_round_trip(tmp_path):
    cal, intr = _network()
    write_export(cal, intr, "anipose", tmp_path / "calibration.toml")
    back = read_anipose_toml(tmp_path / "calibration.toml")
    # floats are written with repr, so only the Rodrigues vector's exp/log costs digits
    _assert_same(cal, back.calibration, 1e-12)
    assert back.intrinsics == intr and back.unit_known
    assert back.calibration.reference_camera == "0" and back.calibration.wand_length_m == 0.6


def test_anipose_toml_is_world_to_camera_and_loads_in_both_orders(tmp_path):
    """aniposelib loads `sorted(keys)`, Pose2Sim the file order: zero-padded tables give both camnet's order."""
    import cv2

    cal, intr = _network(12)
    write_export(cal, intr, "pose2sim", tmp_path / "c.toml")
    doc = tomllib.loads((tmp_path / "c.toml").read_text())
    tables = [k for k in doc if k != "metadata"]
    assert tables == sorted(tables) and [doc[k]["name"] for k in tables] == [str(i) for i in range(12)]
    cam = doc["cam_07"]
    assert cam["fisheye"] is False and cam["size"] == [intr["7"].width, intr["7"].height]
    R_cam_world = cv2.Rodrigues(np.array(cam["rotation"]))[0]
    X_world = np.array([0.3, -0.2, 4.0])
    x_cam = R_cam_world @ X_world + np.array(cam["translation"])  # OpenCV's x_cam = R X + t
    pose = cal.cameras["7"]
    np.testing.assert_allclose(x_cam, pose.R_world_camera.T @ (X_world - pose.t_world_camera), atol=1e-12)
    np.testing.assert_allclose(cam["matrix"], intr["7"].K)
    assert doc["metadata"]["camnet_unit"] == "m" and doc["metadata"]["camnet_uncalibrated"] == ["9"]


# As aniposelib's CameraGroup.dump writes it (toml.dump of Camera.get_dict per camera, then metadata).
ANIPOSELIB_TOML = """\
[cam_0]
name = "A"
size = [ 1920, 1080,]
matrix = [ [ 1400.0, 0.0, 959.5,], [ 0.0, 1402.0, 539.5,], [ 0.0, 0.0, 1.0,],]
distortions = [ -0.12, 0.05, 0.0, 0.0, 0.0,]
rotation = [ 0.0, 0.0, 0.0,]
translation = [ 0.0, 0.0, 0.0,]

[cam_1]
name = "B"
size = [ 1920, 1080,]
matrix = [ [ 1390.0, 0.0, 961.0,], [ 0.0, 1390.0, 541.0,], [ 0.0, 0.0, 1.0,],]
distortions = [ -0.1, 0.04, 0.001, -0.001, 0.0,]
rotation = [ 0.1, -0.7, 0.05,]
translation = [ 812.0, -15.0, 230.0,]

[metadata]
adjusted = true
error = 0.61
"""

# As Pose2Sim's calibration.toml_write writes it: tables named by camera, four distortions, fisheye = false.
POSE2SIM_TOML = """\
[cam_01]
name = "cam_01"
size = [ 1088.0, 1920.0]
matrix = [ [ 1677.0, 0.0, 543.0], [ 0.0, 1677.0, 962.0], [ 0.0, 0.0, 1.0]]
distortions = [ -0.046, 0.14, -0.0002, 0.0001]
rotation = [ 1.67, 1.10, -0.53]
translation = [ 0.55, 0.99, 3.60]
fisheye = false

[cam_02]
name = "cam_02"
size = [ 1088.0, 1920.0]
matrix = [ [ 1682.0, 0.0, 540.0], [ 0.0, 1682.0, 961.0], [ 0.0, 0.0, 1.0]]
distortions = [ -0.048, 0.13, -0.0001, 0.0003]
rotation = [ 1.16, 1.53, -1.22]
translation = [ 0.35, 1.07, 4.20]
fisheye = false

[metadata]
adjusted = false
error = 0.0
"""


def test_aniposelib_and_pose2sim_files_import(tmp_path):
    p = tmp_path / "anipose.toml"
    p.write_text(ANIPOSELIB_TOML)
    f = read_any_calibration(p)
    assert f.format == "anipose" and not f.unit_known  # anipose's unit is its board's (here mm)
    assert f.calibration.reference_camera == "A"  # the camera at the identity
    R_cam_world = so3.exp(np.array([0.1, -0.7, 0.05]))
    np.testing.assert_allclose(f.calibration.cameras["B"].R_world_camera, R_cam_world.T, atol=1e-15)
    np.testing.assert_allclose(f.calibration.cameras["B"].t_world_camera, -R_cam_world.T @ [812.0, -15.0, 230.0],
                               atol=1e-12)
    assert f.intrinsics["B"] == PinholeCamera(1920, 1080, 1390.0, 1390.0, 961.0, 541.0, (-0.1, 0.04, 0.001, -0.001, 0))
    p = tmp_path / "pose2sim.toml"
    p.write_text(POSE2SIM_TOML)
    f = read_any_calibration(p)
    assert sorted(f.calibration.cameras) == ["cam_01", "cam_02"]
    assert f.intrinsics["cam_02"].dist == (-0.048, 0.13, -0.0001, 0.0003, 0.0) and f.intrinsics["cam_02"].width == 1088


@pytest.mark.parametrize(("edit", "message"), [
    (lambda s: s.replace('rotation = [ 0.1, -0.7, 0.05,]\n', ""), "cam_1: missing key(s) 'rotation'"),
    (lambda s: s.replace("[ 1390.0, 0.0, 961.0,]", "[ 1390.0, 2.0, 961.0,]"), "no skew"),
    (lambda s: s.replace("[ 0.0, 1390.0, 541.0,]", "[ 0.0, -1390.0, 541.0,]"), "fx and fy must be > 0"),
    (lambda s: s.replace('name = "B"', 'name = "A"'), "camera name 'A' appears twice"),
    (lambda s: s.replace("rotation = [ 0.1, -0.7, 0.05,]", "rotation = [ 0.1, -0.7,]"), "'rotation' must have shape"),
    (lambda s: s.replace("[ -0.1, 0.04, 0.001, -0.001, 0.0,]", "[ -0.1, 0.04,]"), "4 or 5 values"),
    (lambda s: s.replace("[ -0.1, 0.04, 0.001, -0.001, 0.0,]", "[ -0.1, 0.04, 0.0, 0.0, 0.0, 0.3]"), "past k3"),
    (lambda s: s.replace('name = "B"', 'name = "B"\nfisheye = true'), "fisheye"),
    (lambda s: s.replace("size = [ 1920, 1080,]\nmatrix = [ [ 1390", "size = [ 1920,]\nmatrix = [ [ 1390"),
     "'size' must be [width, height]"),
    (lambda s: s.replace("[cam_1]", "[cam_1"), "not valid TOML"),
])
def test_bad_anipose_files_name_the_table_and_the_problem(tmp_path, edit, message):
    p = tmp_path / "bad.toml"
    p.write_text(edit(ANIPOSELIB_TOML))
    with pytest.raises(InputError, match=f"{p}.*{_re(message)}"):
        read_anipose_toml(p)


def _re(text: str) -> str:
    import re

    return re.escape(text)


def _world_points(cal: Calibration, cid: str, intr: PinholeCamera, n: int = 40, seed: int = 1) -> np.ndarray:
    """Points 2–6 m in front of camera `cid`, inside its image (away from the edges, where distortion is mild)."""
    rng = np.random.default_rng(seed)
    uv = rng.uniform([0.2 * intr.width, 0.2 * intr.height], [0.8 * intr.width, 0.8 * intr.height], size=(n, 2))
    xy = (uv - [intr.cx, intr.cy]) / [intr.fx, intr.fy]
    p_cam = np.column_stack([xy, np.ones(n)]) * rng.uniform(2.0, 6.0, size=(n, 1))
    pose = cal.cameras[cid]
    return p_cam @ pose.R_world_camera.T + pose.t_world_camera


def _camnet_pixels(cal: Calibration, cid: str, intr: PinholeCamera, X_world: np.ndarray) -> np.ndarray:
    pose = cal.cameras[cid]
    return intr.project((X_world - pose.t_world_camera) @ pose.R_world_camera)


def test_aniposelib_loads_the_export(tmp_path):
    """aniposelib's CameraGroup.load reads the export: names in camnet's order, size, K, distortion, world→camera
    pose; its cv2.projectPoints of world points lands on camnet's own projection."""
    from aniposelib.cameras import CameraGroup

    cal, intr = _network()
    write_export(cal, intr, "anipose", tmp_path / "calibration.toml")
    group = CameraGroup.load(str(tmp_path / "calibration.toml"))
    assert group.get_names() == sorted(cal.cameras)
    for cam in group.cameras:
        cid, k, pose = cam.get_name(), intr[cam.get_name()], cal.cameras[cam.get_name()]
        assert tuple(cam.get_size()) == (k.width, k.height)
        np.testing.assert_allclose(cam.get_camera_matrix(), k.K, rtol=1e-12)
        np.testing.assert_allclose(cam.get_distortions(), k.dist, atol=1e-15)
        np.testing.assert_allclose(so3.exp(cam.get_rotation()), pose.R_world_camera.T, atol=1e-12)
        np.testing.assert_allclose(cam.get_translation(), -pose.R_world_camera.T @ pose.t_world_camera, atol=1e-12)
        X = _world_points(cal, cid, k)
        np.testing.assert_allclose(cam.project(X).reshape(-1, 2), _camnet_pixels(cal, cid, k, X), atol=1e-6)


# -- COLMAP text -----------------------------------------------------------------------------------
def test_pycolmap_reads_the_colmap_export(tmp_path):
    """pycolmap.Reconstruction reads the text model: one camera and one image per camnet camera, the OPENCV /
    FULL_OPENCV parameters, cam_from_world = camnet's world→camera pose, and COLMAP's own projection of world
    points equal to camnet's."""
    import pycolmap

    cal, intr = _network()
    write_export(cal, intr, "colmap", tmp_path / "model")
    rec = pycolmap.Reconstruction(str(tmp_path / "model"))
    assert rec.num_cameras() == len(cal.cameras) and rec.num_reg_images() == len(cal.cameras)
    assert rec.num_points3D() == 0
    by_name = {image.name: image for image in rec.images.values()}
    assert sorted(by_name) == sorted(f"{cid}.png" for cid in cal.cameras)
    for cid, k in intr.items():
        image = by_name[f"{cid}.png"]
        cam = rec.cameras[image.camera_id]
        k3 = k.dist[4]
        model = "OPENCV" if k3 == 0.0 else "FULL_OPENCV"
        assert cam.model.name == model and (cam.width, cam.height) == (k.width, k.height)
        np.testing.assert_allclose(cam.calibration_matrix(), k.K, rtol=1e-9)
        np.testing.assert_allclose(cam.params[4:9] if k3 else cam.params[4:8], k.dist if k3 else k.dist[:4],
                                   rtol=1e-9, atol=1e-15)
        pose = cal.cameras[cid]
        cam_from_world = image.cam_from_world()
        np.testing.assert_allclose(cam_from_world.rotation.matrix(), pose.R_world_camera.T, atol=1e-10)
        np.testing.assert_allclose(cam_from_world.translation, -pose.R_world_camera.T @ pose.t_world_camera,
                                   atol=1e-10)
        np.testing.assert_allclose(image.projection_center(), pose.t_world_camera, atol=1e-10)
        X = _world_points(cal, cid, k)
        np.testing.assert_allclose(cam.img_from_cam(cam_from_world * X), _camnet_pixels(cal, cid, k, X), atol=1e-6)


# -- OpenCV FileStorage ----------------------------------------------------------------------------
def test_opencv_yaml_round_trip(tmp_path):
    cal, intr = _network()
    write_export(cal, intr, "opencv", tmp_path / "c.yaml")
    back = read_opencv_yaml(tmp_path / "c.yaml")
    _assert_same(cal, back.calibration, 1e-12)
    assert back.intrinsics == intr and back.calibration.wand_length_m == 0.6 and back.unit_known


def test_plain_opencv_files_import(tmp_path):
    """One map per camera (K, dist, rvec or a 3x3 R, T; OpenCV's x_cam = R X + T), and EasyMocap's flat layout."""
    import cv2

    cal, intr = _network(3)
    fs = cv2.FileStorage(str(tmp_path / "plain.yml"), cv2.FILE_STORAGE_WRITE)
    for cid, pose in cal.cameras.items():
        R_cw = pose.R_world_camera.T
        fs.startWriteStruct(f"cam{cid}", cv2.FileNode_MAP)
        fs.write("K", intr[cid].K)
        fs.write("D", np.asarray(intr[cid].dist).reshape(1, 5))
        fs.write("R" if cid == "1" else "rvec", R_cw if cid == "1" else cv2.Rodrigues(R_cw)[0])
        fs.write("T", (-R_cw @ pose.t_world_camera).reshape(3, 1))
        fs.write("image_width", intr[cid].width)
        fs.write("image_height", intr[cid].height)
        fs.endWriteStruct()
    fs.release()
    back = read_any_calibration(tmp_path / "plain.yml")
    _assert_same(Calibration("0", 0.6, {f"cam{c}": p for c, p in cal.cameras.items()}), back.calibration, 1e-9)
    assert back.intrinsics["cam2"] == intr["2"] and not back.unit_known

    fs = cv2.FileStorage(str(tmp_path / "extri.yml"), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("names", cv2.FileNode_SEQ)
    for cid in cal.cameras:
        fs.write("", f"0{cid}")
    fs.endWriteStruct()
    for cid, pose in cal.cameras.items():
        R_cw = pose.R_world_camera.T
        fs.write(f"R_0{cid}", cv2.Rodrigues(R_cw)[0])
        fs.write(f"Rot_0{cid}", R_cw)
        fs.write(f"T_0{cid}", (-R_cw @ pose.t_world_camera).reshape(3, 1))
    fs.release()
    back = read_any_calibration(tmp_path / "extri.yml")
    assert back.intrinsics == {}  # poses only: the solve then needs --intrinsics
    np.testing.assert_allclose(back.calibration.cameras["02"].t_world_camera, cal.cameras["2"].t_world_camera,
                               atol=1e-9)


def test_bad_opencv_files(tmp_path):
    import cv2

    p = tmp_path / "bad.yaml"
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("left", cv2.FileNode_MAP)
    fs.write("R", np.diag([1.0, 1.0, -1.0]))
    fs.write("T", np.zeros((3, 1)))
    fs.endWriteStruct()
    fs.release()
    with pytest.raises(InputError, match=f"{p}: left: R is not a rotation matrix"):
        read_opencv_yaml(p)
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("left", cv2.FileNode_MAP)
    fs.write("rvec", np.zeros((3, 1)))
    fs.endWriteStruct()
    fs.release()
    with pytest.raises(InputError, match="left: has rvec but no T"):
        read_opencv_yaml(p)
    p.write_text("%YAML:1.0\nbad: [\n")
    with pytest.raises(InputError, match="not an OpenCV FileStorage file"):
        read_opencv_yaml(p)
    with pytest.raises(InputError, match=r"unknown calibration format '\.txt'"):
        read_any_calibration(tmp_path / "c.txt")


# -- the CLI ---------------------------------------------------------------------------------------
def test_export_converts_files(tmp_path, cli):
    cal, intr = _network()
    write_calibration(tmp_path / "calibration.json", cal)
    write_intrinsics(tmp_path / "intrinsics.json", intr)
    code, out, err = cli(["calibrate", "export", "--from", str(tmp_path / "calibration.json"), "--intrinsics",
                           str(tmp_path / "intrinsics.json"), "-f", "pose2sim", "-o", str(tmp_path / "c.toml")])
    assert code == 0, err
    assert "4 camera(s) from" in out and "1 uncalibrated" in out
    # and on: the TOML carries its intrinsics, so no --intrinsics
    code, out, err = cli(["calibrate", "export", "--from", str(tmp_path / "c.toml"), "-f", "colmap", "-o",
                           str(tmp_path / "colmap")])
    assert code == 0, err
    assert (tmp_path / "colmap" / "cameras.txt").read_text().count("OPENCV") == 4
    code, _, err = cli(["calibrate", "export", "--from", str(tmp_path / "calibration.json"), "-f", "anipose", "-o",
                         str(tmp_path / "x.toml")])
    assert code == 2 and "--intrinsics" in err and "camera(s) 0, 1, 2, 3" in err and "Traceback" not in err
    code, _, err = cli(["calibrate", "export", "--from", str(tmp_path / "c.toml"), "-f", "ply", "-o", "x"])
    assert code == 2 and "--format" in err and "anipose" in err


# -- Blender ---------------------------------------------------------------------------------------
class _Linker(list):
    def link(self, item):
        self.append(item)


class _Object(dict):
    """A Blender object: attributes as set by the script, custom properties as items."""

    def __init__(self, name, data):
        super().__init__()
        self.name, self.data, self.parent = name, data, None


class _Objects:
    def __init__(self, scene):
        self.all: list[_Object] = []
        self.scene = scene

    def new(self, name, data):
        obj = _Object(name, data)
        self.all.append(obj)
        return obj

    def remove(self, obj, do_unlink=False):
        assert do_unlink
        self.all.remove(obj)
        for coll in self.scene.collections.values():
            if obj in coll.objects:
                coll.objects.remove(obj)


class _Collections(dict):
    def new(self, name):
        self[name] = types.SimpleNamespace(name=name, objects=_Linker())
        return self[name]


class _Matrix:
    def __init__(self, rows):
        self.rows = np.array(rows, dtype=float)


def _fake_blender():
    data = types.SimpleNamespace(collections=_Collections(), cameras=types.SimpleNamespace(
        new=lambda name: types.SimpleNamespace(name=name)))
    data.objects = _Objects(data)
    scene = types.SimpleNamespace(unit_settings=types.SimpleNamespace(), render=types.SimpleNamespace(),
                                  collection=types.SimpleNamespace(children=_Linker()), camera=None)
    bpy = types.ModuleType("bpy")
    bpy.data, bpy.context = data, types.SimpleNamespace(scene=scene)
    mathutils = types.ModuleType("mathutils")
    mathutils.Matrix = _Matrix
    return bpy, mathutils


def _blender_pixel(X_world, obj, render) -> np.ndarray:
    """Blender's perspective camera, as source/blender/blenkernel/intern/camera.cc computes its view plane
    (BKE_camera_params_compute_viewplane, zoom 1, no offset), then the pixel in camnet's convention."""
    cam = obj.data
    winx = render.resolution_x * render.resolution_percentage / 100
    winy = render.resolution_y * render.resolution_percentage / 100
    ycor = render.pixel_aspect_y / render.pixel_aspect_x
    sensor = cam.sensor_height if cam.sensor_fit == "VERTICAL" else cam.sensor_width
    fit = cam.sensor_fit
    if fit == "AUTO":
        fit = "HORIZONTAL" if render.pixel_aspect_x * winx >= render.pixel_aspect_y * winy else "VERTICAL"
    viewfac = winx if fit == "HORIZONTAL" else ycor * winy
    pixsize = sensor * cam.clip_start / cam.lens / viewfac
    xmin = (-0.5 * winx + cam.shift_x * viewfac) * pixsize
    ymin = (-0.5 * ycor * winy + cam.shift_y * viewfac) * pixsize
    p = np.linalg.inv(obj.matrix_world.rows) @ np.append(X_world, 1.0)  # Blender camera axes, looking down -z
    assert p[2] < 0
    x, y = p[0] * cam.clip_start / -p[2], p[1] * cam.clip_start / -p[2]  # on the view plane at clip_start
    from_left_px = (x - xmin) / pixsize
    from_bottom_px = (y - ymin) / (ycor * pixsize)
    return np.array([from_left_px - 0.5, winy - from_bottom_px - 0.5])  # (0, 0): centre of the top-left pixel


def test_blender_script_reproduces_every_camera(tmp_path, monkeypatch):
    cal, intr = _network(5, seed=3)
    # both pixel aspects (fx > fy and fx < fy) and an off-centre principal point are covered
    assert any(k.fx > k.fy for k in intr.values()) and any(k.fx < k.fy for k in intr.values())
    path = write_export(cal, intr, "blender", tmp_path / "cameras.py", sensor_width_mm=23.5)[0]
    bpy, mathutils = _fake_blender()
    monkeypatch.setitem(sys.modules, "bpy", bpy)
    monkeypatch.setitem(sys.modules, "mathutils", mathutils)
    runpy.run_path(str(path))
    script = runpy.run_path(str(path))  # a second run replaces the first one's objects
    coll = bpy.data.collections["camnet"]
    assert len(coll.objects) == 6 and len(bpy.data.objects.all) == 6 and len(bpy.context.scene.collection.children) == 1
    scene = bpy.context.scene
    assert scene.unit_settings.system == "METRIC" and scene.unit_settings.scale_length == 1.0
    assert scene.camera["camnet_id"] == "0" and scene.render.resolution_x == intr["0"].width
    world = next(o for o in coll.objects if o.data is None)
    rng = np.random.default_rng(1)
    for cid, pose in cal.cameras.items():
        obj = script["use_camera"](cid)
        assert obj.parent is world and obj["camnet_dist"] == list(intr[cid].dist)
        assert obj.data.lens_unit == "MILLIMETERS"
        assert obj.data.sensor_width == 23.5 and obj.data.type == "PERSP"
        k = intr[cid]
        pinhole = PinholeCamera(k.width, k.height, k.fx, k.fy, k.cx, k.cy)  # Blender renders without distortion
        for _ in range(5):
            uv = rng.uniform([0, 0], [k.width - 1, k.height - 1])
            depth_m = rng.uniform(0.5, 20.0)
            X_cam = np.append((uv - [k.cx, k.cy]) / [k.fx, k.fy], 1.0) * depth_m
            X_world = pose.R_world_camera @ X_cam + pose.t_world_camera
            np.testing.assert_allclose(pinhole.project(pose.R_world_camera.T @ (X_world - pose.t_world_camera)), uv,
                                       atol=1e-9)
            np.testing.assert_allclose(_blender_pixel(X_world, obj, scene.render), uv, atol=1e-6)
    assert json.loads(json.dumps(script["CAMNET"]))["reference_camera"] == "0"


def test_blender_export_needs_every_camera_model(tmp_path):
    cal, intr = _network(3)
    del intr["2"]
    with pytest.raises(InputError, match=r"camera\(s\) 2"):
        write_export(cal, intr, "blender", tmp_path / "cameras.py")
    with pytest.raises(InputError, match="--sensor-width-mm"):
        write_export(cal, _network(3)[1], "blender", tmp_path / "cameras.py", sensor_width_mm=0.0)


def test_export_paths_are_written_atomically(tmp_path):
    cal, intr = _network(2)
    for fmt, name in (("anipose", "c.toml"), ("blender", "c.py")):
        assert write_export(cal, intr, fmt, tmp_path / "sub" / name) == [Path(tmp_path / "sub" / name)]
    assert sorted(p.name for p in (tmp_path / "sub").iterdir()) == ["c.py", "c.toml"]
