"""Write a scenario's files: observations.csv, intrinsics.json, ground_truth.json."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

from camnet.calib.formats import write_ground_truth, write_intrinsics, write_observations
from camnet.world.scenarios import build_scenario


def run_scenario(name: str, *, seed: int, out_dir: str | Path, overrides: dict[str, Any] | None = None) -> str:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sc = build_scenario(name, seed=seed, overrides=overrides)
    obs, injected = sc.observations()
    write_observations(out / "observations.csv", obs)
    write_intrinsics(out / "intrinsics.json", sc.intrinsics)
    cfg = asdict(sc.config)
    write_ground_truth(
        out / "ground_truth.json",
        cameras={cid: (T[:3, :3], T[:3, 3]) for cid, T in sc.T_world_cam.items()},
        wand_length_m=sc.wand_length_m,
        scenario={"name": sc.config.name, "seed": seed, "config": cfg},
        extra={"injected": injected},
    )
    return (f"wrote {out}/observations.csv ({len(obs)} rows, {len(sc.camera_ids)} cameras, "
            f"{len(sc.frame_times_s)} frames), intrinsics.json, ground_truth.json; "
            f"injected: {injected['dropped_leds']} dropped LEDs, {len(injected['reflections'])} reflections, "
            f"{len(injected['swaps'])} swaps")
