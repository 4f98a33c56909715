"""Write a scenario's files: observations.csv, intrinsics.json, ground_truth.json (and, asked for,
intrinsics_guess.json: the focal lengths off by a given fraction, marked for the wand solve to estimate)."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

from camnet.calib.formats import write_ground_truth, write_intrinsics, write_observations
from camnet.world.scenarios import build_scenario, focal_guesses


def run_scenario(name: str, *, seed: int, out_dir: str | Path, overrides: dict[str, Any] | None = None,
                 focal_error_pct: float | None = None) -> str:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sc = build_scenario(name, seed=seed, overrides=overrides)
    obs, injected = sc.observations()
    write_observations(out / "observations.csv", obs)
    write_intrinsics(out / "intrinsics.json", sc.intrinsics)
    guess = ""
    if focal_error_pct is not None:
        if not 0 <= focal_error_pct < 100:
            from camnet.errors import InputError

            raise InputError(f"must be in [0, 100) %, found {focal_error_pct}", where="--focal-error-pct")
        write_intrinsics(out / "intrinsics_guess.json", focal_guesses(sc.intrinsics, focal_error_pct / 100, seed),
                         {cid: ("focal",) for cid in sc.camera_ids})
        guess = f", intrinsics_guess.json (focal lengths ±{focal_error_pct:g} %, marked to estimate)"
    cfg = asdict(sc.config)
    write_ground_truth(
        out / "ground_truth.json",
        cameras={cid: (T[:3, :3], T[:3, 3]) for cid, T in sc.T_world_cam.items()},
        wand_length_m=sc.wand_length_m,
        scenario={"name": sc.config.name, "seed": seed, "config": cfg},
        extra={"injected": injected,
               **({"clocks": {cid: clk.as_dict() for cid, clk in sc.clocks.items()}} if sc.clocks else {})},
    )
    return (f"wrote {out}/observations.csv ({len(obs)} rows, {len(sc.camera_ids)} cameras, "
            f"{_frames(sc)}), intrinsics.json, ground_truth.json{guess}; "
            f"injected: {injected['dropped_leds']} dropped LEDs, {len(injected['reflections'])} reflections, "
            f"{len(injected['swaps'])} swaps")


def _frames(sc) -> str:
    if not sc.free_running:
        return f"{len(sc.frame_times_s)} frames"
    rates = sorted({clk.rate_hz for clk in sc.clocks.values()})
    return f"free-running cameras at {'/'.join(f'{r:g}' for r in rates)} Hz, clocks in ground_truth.json"
