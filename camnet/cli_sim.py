"""`camnet sim ...`: synthetic worlds and simulated camera networks."""

from __future__ import annotations

from pathlib import Path

import typer

NAME = "sim"
app = typer.Typer(help="Simulated camera networks: scenarios (synthetic worlds) and runs of the node logic.",
                  no_args_is_help=True)


@app.command("scenario")
def scenario_cmd(
    name: str = typer.Argument(..., help="Scenario name from configs/scenarios/ (e.g. cube50, room12) or a .toml path."),
    out: Path = typer.Option(..., "--out", "-o", help="Directory to write observations.csv, intrinsics.json, "
                             "ground_truth.json into (created)."),
    seed: int = typer.Option(0, "--seed", "-s", help="Random seed: the same seed gives the same files."),
    duration_s: float = typer.Option(None, "--duration-s", help="Override the scenario's duration (s)."),
    drop_rate: float = typer.Option(None, "--drop-rate", help="Fraction of LED sightings dropped."),
    reflection_rate: float = typer.Option(None, "--reflection-rate",
                                          help="Fraction of rows with one LED replaced by a stray blob nearby."),
    swap_rate: float = typer.Option(None, "--swap-rate", help="Fraction of rows with the two LEDs' identities swapped."),
) -> None:
    """Write a synthetic world's observations, intrinsics and ground truth.

    Example: camnet sim scenario cube50 --seed 0 --out out/cube50
    """
    from camnet.sim.run_scenario import run_scenario

    overrides = {}
    if duration_s is not None:
        overrides["wand.duration_s"] = duration_s
    for key, v in (("drop_rate", drop_rate), ("reflection_rate", reflection_rate), ("swap_rate", swap_rate)):
        if v is not None:
            overrides[f"realism.{key}"] = v
    summary = run_scenario(name, seed=seed, out_dir=out, overrides=overrides)
    typer.echo(summary)


@app.command("list")
def list_cmd() -> None:
    """List the scenarios in configs/scenarios/."""
    from camnet.sim.scenarios import load_scenario_config, scenario_names

    for n in scenario_names():
        typer.echo(f"{n:12s} {load_scenario_config(n).description}")
