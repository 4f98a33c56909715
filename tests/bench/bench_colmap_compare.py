"""camnet's central feature solve beside COLMAP's incremental pipeline (pycolmap) on the same rendered images
(issue 21's must-show): cameras registered, mean reprojection error, camera centre and rotation error against the
ground truth after a similarity fit, focal error, run time.

    OMP_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python tests/bench/bench_colmap_compare.py [--views 12]
        [--seeds 0] [--kinds building room courtyard] [--modes known estimate-focal] [--out DIR] [--json out.json]

Per kind and seed the scene is written as `camnet sim scene KIND --views N --seed S --out DIR/KIND_S` writes it
(make_scene + write_scene: images, intrinsics.json, ground_truth.json). Two camera models, the same for both
pipelines:

* `known`: the true intrinsics (intrinsics.json) held fixed — camnet `calibrate solve --features --intrinsics`;
  COLMAP with one OPENCV camera per image carrying those parameters, none refined (mapper and bundle adjustment).
* `estimate-focal`: principal point and distortion known, the focal length estimated from a 60° start —
  camnet `--intrinsics --estimate-focal`; COLMAP with the same start parameters and only the focal length refined.

camnet runs through `run_feature_solve` (the code of `camnet calibrate solve --features`). COLMAP runs
`extract_features` (SIFT, CPU), `match_exhaustive` and `incremental_mapping`, each on one thread, with a fixed
random seed; its largest model is scored. Scoring (both alike): the estimate's cameras as θ = (ω, C, f), a 7-dof
similarity to the truth (`camnet.vision.bp.align_similarity`, as the graph simulator scores), then
`camnet.calib.score.score` (the code of `camnet calibrate score`) of the aligned calibration against
ground_truth.json; its rigid-fit RMS errors are the table's centre and rotation errors, over each pipeline's own
registered cameras ("own", the similarity fitted to those) and over the cameras both registered ("common", the
similarity fitted to those only). Reprojection: each pipeline's own mean over its own kept observations
(camnet: `mean_reprojection_px`; COLMAP: `Reconstruction.compute_mean_reprojection_error`). Time: wall clock and
process CPU time of the whole pipeline (features, matching, solve), each on one thread of a shared machine (the
CPU time is the steadier figure when other jobs share the cores).
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from camnet.calib.feature_solve import camera_id_of, run_feature_solve
from camnet.calib.formats import Calibration, CameraPose, read_calibration, read_intrinsics, sorted_ids
from camnet.calib.score import score
from camnet.geometry import so3
from camnet.vision.bp import align_similarity
from camnet.world.textured import make_scene, write_scene

FOV_START_DEG = 60.0  # the focal start of both pipelines in `estimate-focal` (camnet's --fov-deg default)


def _theta(poses: dict[str, np.ndarray], f_px: dict[str, float], ids: list[str]) -> np.ndarray:
    """θ rows (ω = log R_cam_world, C, f) of `ids` from T_world_cam."""
    return np.stack([np.r_[so3.log(poses[c][:3, :3].T), poses[c][:3, 3], f_px[c]] for c in ids])


def score_estimate(truth: Calibration, true_f: dict[str, float], T_world_cam: dict[str, np.ndarray],
                   f_px: dict[str, float]) -> dict:
    """Centre (m) and rotation (°) RMS after a similarity fit to the truth, and focal RMS (%), over the cameras."""
    ids = sorted_ids(c for c in T_world_cam if c in truth.cameras)
    if len(ids) < 2:
        return {"registered": len(ids), "centre_m": math.nan, "rotation_deg": math.nan, "focal_pct": math.nan}
    T_true = {c: truth.cameras[c].T_world_camera for c in ids}
    g = align_similarity(_theta(T_world_cam, f_px, ids), _theta(T_true, true_f, ids))
    th = g.apply_theta(_theta(T_world_cam, f_px, ids))
    aligned = Calibration(ids[0], math.nan, {c: CameraPose(so3.exp(th[k, :3]).T, th[k, 3:6].copy(), None, None)
                                             for k, c in enumerate(ids)})
    s = score(truth, aligned)
    focal = [100.0 * abs(f_px[c] / true_f[c] - 1.0) for c in ids]
    return {"registered": len(ids), "centre_m": s["fitted_translation_rmse_m"],
            "rotation_deg": s["fitted_rotation_rmse_deg"], "focal_pct": float(np.sqrt(np.mean(np.square(focal))))}


def run_camnet(scene_dir: Path, work: Path, mode: str) -> dict:
    images = sorted(scene_dir.glob("view_*.png"))
    out = work / f"camnet_{mode}.json"
    t0, c0 = time.perf_counter(), time.process_time()
    run_feature_solve([str(p) for p in images], out, intrinsics=scene_dir / "intrinsics.json",
                      fov_deg=FOV_START_DEG, estimate_focal=mode == "estimate-focal")
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    cal = read_calibration(out)
    intr = read_intrinsics(out.with_name(out.stem + ".intrinsics.json"))
    return {"T_world_cam": {c: p.T_world_camera for c, p in cal.cameras.items()},
            "f_px": {c: intr[c].fx for c in cal.cameras}, "mean_px": float(cal.summary["mean_reprojection_px"]),
            "time_s": elapsed, "cpu_s": cpu, "models": 1}


def run_colmap(scene_dir: Path, work: Path, mode: str) -> dict:
    import pycolmap

    intr = read_intrinsics(scene_dir / "intrinsics.json")
    db = work / f"colmap_{mode}.db"
    sparse = work / f"colmap_{mode}"
    for p in (db, sparse):
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
    sparse.mkdir(parents=True)
    t0, c0 = time.perf_counter(), time.process_time()
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = 1
    for path in sorted(scene_dir.glob("view_*.png")):
        k = intr[camera_id_of(path)]
        f0 = 0.5 * k.width / math.tan(math.radians(FOV_START_DEG) / 2.0)
        fx, fy = (k.fx, k.fy) if mode == "known" else (f0, f0)
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = "OPENCV"  # fx fy cx cy k1 k2 p1 p2: the scenes' k3 is 0
        reader.camera_params = ",".join(repr(float(v)) for v in (fx, fy, k.cx, k.cy, *k.dist[:4]))
        # one call per image: each image gets its own camera with its own parameters
        pycolmap.extract_features(db, scene_dir, image_names=[path.name], camera_mode=pycolmap.CameraMode.PER_IMAGE,
                                  reader_options=reader, extraction_options=extraction, device=pycolmap.Device.cpu)
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = 1
    pycolmap.match_exhaustive(db, matching_options=matching, device=pycolmap.Device.cpu)
    opts = pycolmap.IncrementalPipelineOptions()
    opts.num_threads = 1
    opts.random_seed = 0
    opts.ba_refine_focal_length = mode == "estimate-focal"
    opts.ba_refine_principal_point = False
    opts.ba_refine_extra_params = False
    opts.mapper.abs_pose_refine_focal_length = mode == "estimate-focal"
    opts.mapper.abs_pose_refine_extra_params = False
    models = pycolmap.incremental_mapping(db, scene_dir, sparse, options=opts)
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    if not models:
        return {"T_world_cam": {}, "f_px": {}, "mean_px": math.nan, "time_s": elapsed, "cpu_s": cpu,
                "models": 0}
    rec = max(models.values(), key=lambda r: r.num_reg_images())
    T, f = {}, {}
    for image in rec.images.values():
        if not image.has_pose:
            continue
        cid = camera_id_of(image.name)
        cam_from_world = image.cam_from_world()
        R_cw = cam_from_world.rotation.matrix()
        T[cid] = np.eye(4)
        T[cid][:3, :3] = R_cw.T
        T[cid][:3, 3] = image.projection_center()
        f[cid] = float(rec.cameras[image.camera_id].params[0])
    return {"T_world_cam": T, "f_px": f, "mean_px": float(rec.compute_mean_reprojection_error()),
            "time_s": elapsed, "cpu_s": cpu, "models": len(models)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--views", type=int, default=12)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--kinds", nargs="+", default=["building", "room", "courtyard"])
    ap.add_argument("--modes", nargs="+", default=["known", "estimate-focal"], choices=["known", "estimate-focal"])
    ap.add_argument("--out", default=None, help="keep scenes and models here (default: a temporary folder)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    root = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="colmap_compare_"))
    rows, raw = [], []
    for kind in a.kinds:
        for seed in a.seeds:
            scene_dir = root / f"{kind}_{seed}"
            write_scene(make_scene(kind, a.views, seed), scene_dir)
            truth = read_calibration(scene_dir / "ground_truth.json")
            true_f = {c: k.fx for c, k in read_intrinsics(scene_dir / "intrinsics.json").items()}
            for mode in a.modes:
                runs = {name: run(scene_dir, scene_dir, mode) for name, run in (("camnet", run_camnet),
                                                                                 ("COLMAP", run_colmap))}
                common = set.intersection(*(set(r["T_world_cam"]) for r in runs.values()))
                for name, r in runs.items():
                    s = score_estimate(truth, true_f, r["T_world_cam"], r["f_px"])
                    sc = score_estimate(truth, true_f, {c: r["T_world_cam"][c] for c in common},
                                        {c: r["f_px"][c] for c in common})
                    focal = "held" if mode == "known" else f"{s['focal_pct']:.2f} / {sc['focal_pct']:.2f}"
                    rows.append([kind, seed, mode, name, f"{s['registered']}/{a.views}", r["models"],
                                 f"{r['mean_px']:.3f}", f"{s['centre_m']:.3f} / {sc['centre_m']:.3f}",
                                 f"{s['rotation_deg']:.3f} / {sc['rotation_deg']:.3f}", focal, len(common),
                                 f"{r['time_s']:.1f}", f"{r['cpu_s']:.1f}"])
                    raw.append({"kind": kind, "seed": seed, "mode": mode, "pipeline": name, **s,
                                "common": {**sc, "cameras": sorted_ids(common)},
                                "mean_reprojection_px": r["mean_px"], "time_s": r["time_s"], "cpu_s": r["cpu_s"],
                                "models": r["models"],
                                "cameras": sorted_ids(r["T_world_cam"])})
                    print(" ".join(str(x) for x in rows[-1]), flush=True)
    head = ["kind", "seed", "intrinsics", "pipeline", "registered", "models", "mean reproj px",
            "centre RMS m (own / common)", "rotation RMS ° (own / common)", "focal RMS % (own / common)", "common",
            "wall s", "CPU s"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        print("| " + " | ".join(str(x) for x in r) + " |")
    if a.json:
        Path(a.json).write_text(json.dumps(raw, indent=1))


if __name__ == "__main__":
    main()
