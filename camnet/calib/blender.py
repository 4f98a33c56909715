"""`camnet calibrate export --format blender`: a Python script that, run inside Blender, builds one camera object per
calibrated camera (pose, lens, sensor, shift, resolution) under an empty at camnet's world origin.

Blender's camera model (source/blender/blenkernel/intern/camera.cc, BKE_camera_params_compute_viewplane): with
sensor_fit HORIZONTAL the view plane at depth d is `resolution_x` pixels of `sensor_width * d / lens` each across,
`ycor = pixel_aspect_y / pixel_aspect_x` times taller, shifted by `shift * resolution_x` pixels. So

    lens_mm = fx · sensor_width_mm / W              fy = fx / ycor
    shift_x = ((W - 1) / 2 - cx) / W                shift_y = (cy - (H - 1) / 2) · ycor / W

with camnet's pixel-centre convention ((0, 0) is the centre of the top-left pixel). A Blender camera looks down
its local −Z with +Y up; OpenCV's camera looks down +Z with +Y down: T_world_blendercam = T_world_cam · diag(1, −1,
−1, 1). Blender renders without lens distortion; the distortion is kept as custom properties on each camera.
"""

from __future__ import annotations

import math
import pprint
from pathlib import Path

import numpy as np

from camnet.calib.formats import Calibration, atomic_text, sorted_ids
from camnet.errors import InputError
from camnet.geometry.camera import PinholeCamera

# OpenCV camera axes (x right, y down, z forward) to Blender's (x right, y up, looking down -z)
T_CVCAM_BLENDERCAM = np.diag([1.0, -1.0, -1.0, 1.0])
COLLECTION = "camnet"
WORLD_OBJECT = "camnet world"


def blender_camera(k: PinholeCamera, sensor_width_mm: float) -> dict:
    """Blender camera data and render settings that reproduce the pinhole part of `k` (no distortion)."""
    if not (math.isfinite(sensor_width_mm) and sensor_width_mm > 0):
        raise InputError(f"the sensor width must be > 0 mm, found {sensor_width_mm!r}", where="--sensor-width-mm")
    ycor = k.fx / k.fy  # pixel_aspect_y / pixel_aspect_x; Blender wants both >= 1
    pixel_aspect = (1.0, ycor) if ycor >= 1.0 else (1.0 / ycor, 1.0)
    return {
        "lens_mm": k.fx * sensor_width_mm / k.width,
        "sensor_fit": "HORIZONTAL",
        "sensor_width_mm": float(sensor_width_mm),
        "sensor_height_mm": float(sensor_width_mm) * k.height * ycor / k.width,
        "shift_x": ((k.width - 1) / 2.0 - k.cx) / k.width,
        "shift_y": (k.cy - (k.height - 1) / 2.0) * ycor / k.width,
        "resolution_px": [int(k.width), int(k.height)],
        "pixel_aspect": [float(pixel_aspect[0]), float(pixel_aspect[1])],
    }


def blender_scene(cal: Calibration, intr: dict[str, PinholeCamera], sensor_width_mm: float = 36.0) -> dict:
    """Everything the script sets, as plain numbers: it is embedded in the script as a Python literal."""
    missing = [cid for cid in sorted_ids(cal.cameras) if cid not in intr]
    if missing:
        raise InputError(f"a Blender script needs the intrinsics of every calibrated camera; missing for camera(s) "
                         f"{', '.join(missing)}", where="--intrinsics")
    ids = sorted_ids(cal.cameras)
    centres_m = np.array([np.asarray(cal.cameras[cid].t_world_camera, float) for cid in ids])
    extent_m = float(np.ptp(centres_m, axis=0).max()) if len(ids) > 1 else 1.0
    extent_m = max(extent_m, 1.0)
    cameras = []
    for cid in ids:
        T_world_blendercam = cal.cameras[cid].T_world_camera @ T_CVCAM_BLENDERCAM
        cameras.append({
            "id": cid,
            "object": f"camnet {cid}",
            "matrix_world": [[float(v) for v in row] for row in T_world_blendercam],
            **blender_camera(intr[cid], sensor_width_mm),
            "clip_start_m": 0.01,
            "clip_end_m": 10.0 * extent_m,  # the whole network and well beyond, from any camera
            "display_size_m": 0.05 * extent_m,
            "intrinsics": intr[cid].to_dict(),
        })
    ref = cal.reference_camera if cal.reference_camera in cal.cameras else ids[0]
    return {"collection": COLLECTION, "world_object": WORLD_OBJECT, "world_display_size_m": 0.1 * extent_m,
            "reference_camera": ref, "cameras": cameras}


_SCRIPT = '''"""camnet cameras for Blender: {n} camera(s) of a camnet calibration, in its world frame (metres; for a
camnet solve, the frame of the reference camera {ref}).

Run it with `blender --python {name}`, from Blender's Text Editor (Open, then Run Script), or in Blender's
Python console with exec(open("/path/to/{name}").read()). It makes the collection "camnet" with an empty
"camnet world" at camnet's world origin and one camera "camnet <id>" per camnet camera, parented to that empty:
rotate or move the empty to place the whole network in your scene. Running it again replaces what it made.

Blender keeps one render resolution per scene: use_camera("<id>") makes a camera the scene camera with its
resolution and pixel aspect (camera {ref} is set up when the script runs). Blender renders an ideal pinhole
image: the camera's OpenCV distortion is kept as the custom properties camnet_dist, camnet_fx, ... only.
Written by camnet calibrate export --format blender.
"""

import bpy
from mathutils import Matrix

CAMNET = {data}


def use_camera(camera_id):
    """Make camnet camera `camera_id` the scene camera, with its render resolution and pixel aspect."""
    spec = next(c for c in CAMNET["cameras"] if c["id"] == str(camera_id))
    collection = bpy.data.collections[CAMNET["collection"]]
    obj = next(o for o in collection.objects if o.get("camnet_id") == spec["id"])
    scene = bpy.context.scene
    scene.camera = obj
    scene.render.resolution_x, scene.render.resolution_y = spec["resolution_px"]
    scene.render.resolution_percentage = 100
    scene.render.pixel_aspect_x, scene.render.pixel_aspect_y = spec["pixel_aspect"]
    return obj


def build():
    scene = bpy.context.scene
    scene.unit_settings.system = "METRIC"
    scene.unit_settings.scale_length = 1.0
    collection = bpy.data.collections.get(CAMNET["collection"])
    if collection is None:
        collection = bpy.data.collections.new(CAMNET["collection"])
        scene.collection.children.link(collection)
    for obj in list(collection.objects):
        bpy.data.objects.remove(obj, do_unlink=True)
    world = bpy.data.objects.new(CAMNET["world_object"], None)
    world.empty_display_type = "ARROWS"
    world.empty_display_size = CAMNET["world_display_size_m"]
    collection.objects.link(world)
    for spec in CAMNET["cameras"]:
        data = bpy.data.cameras.new(spec["object"])
        data.type = "PERSP"
        data.lens_unit = "MILLIMETERS"
        data.sensor_fit = spec["sensor_fit"]
        data.sensor_width = spec["sensor_width_mm"]
        data.sensor_height = spec["sensor_height_mm"]
        data.lens = spec["lens_mm"]
        data.shift_x = spec["shift_x"]
        data.shift_y = spec["shift_y"]
        data.clip_start = spec["clip_start_m"]
        data.clip_end = spec["clip_end_m"]
        data.display_size = spec["display_size_m"]
        obj = bpy.data.objects.new(spec["object"], data)
        collection.objects.link(obj)
        obj.parent = world
        obj.matrix_world = Matrix(spec["matrix_world"])
        obj["camnet_id"] = spec["id"]
        for key, value in spec["intrinsics"].items():
            obj["camnet_" + key] = value
    use_camera(CAMNET["reference_camera"])


build()
'''


def blender_script(cal: Calibration, intr: dict[str, PinholeCamera], sensor_width_mm: float = 36.0,
                   name: str = "cameras.py") -> str:
    scene = blender_scene(cal, intr, sensor_width_mm)

    def in_docstring(text: str) -> str:  # a quote or backslash would end or escape the script's docstring
        return text.replace("\\", "/").replace('"', "'")

    return _SCRIPT.format(n=len(scene["cameras"]), ref=in_docstring(scene["reference_camera"]),
                          name=in_docstring(name),
                          data=pprint.pformat(scene, width=116, sort_dicts=False))


def write_blender_script(cal: Calibration, intr: dict[str, PinholeCamera], path: str | Path, *,
                         sensor_width_mm: float = 36.0) -> Path:
    path = Path(path)
    text = blender_script(cal, intr, sensor_width_mm, path.name)
    with atomic_text(path) as f:
        f.write(text)
    return path
