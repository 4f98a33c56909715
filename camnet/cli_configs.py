"""`camnet configs ...`: the configuration files that ship with camnet (scenarios, PTZ profiles, the radio model,
example node, tracking, Zenoh and systemd configs), where they are installed, and a copy of one to edit."""

from __future__ import annotations

from pathlib import Path

import typer

NAME = "configs"
app = typer.Typer(
    help="The configuration files packaged with camnet (configs/ of the repository): list them, copy one out to "
    "edit, then pass the copy's path where a name is taken (docs/configs.md).\n\n"
    "Example: camnet configs copy scenarios/cube50.toml my-room.toml; camnet sim scenario my-room.toml --out out",
    no_args_is_help=True,
)


@app.command("list")
def list_cmd() -> None:
    """The folder the packaged configs are read from, then every file in it (relative paths).

    Example: camnet configs list
    """
    from camnet.packaged import packaged_listing, packaged_root

    typer.echo(f"packaged configs in {packaged_root()}")
    for name in packaged_listing():
        typer.echo(f"  {name}")


@app.command("copy")
def copy_cmd(
    name: str = typer.Argument(..., help="A file as `camnet configs list` shows it (node.example.toml, "
                               "ptz/evi-d70.toml), a folder (scenarios, zenoh) for all of its files, or . for all."),
    dest: Path = typer.Argument(None, help="File or existing directory to copy to; a folder's files go into this "
                                "directory, keeping their relative paths (default: NAME's last part in the working "
                                "directory; configs for .)."),
    force: bool = typer.Option(False, "--force", "-f", help="Overwrite files that exist."),
) -> None:
    """Copy a packaged config (or a folder of them) out to edit; the copy is used by giving its path:
    `camnet sim scenario my.toml`, `--model my-head.toml`, `--radio-config my-radio.toml`,
    `camnet daemon --config node.toml`.

    Example: camnet configs copy . my-configs   (then edit my-configs/node.example.toml, which refers to
    zenoh/router-lan.json5 beside it; camnet daemon --config my-configs/node.example.toml)
    """
    from camnet.packaged import copy_packaged

    for p in copy_packaged(name, dest, force=force):
        typer.echo(f"wrote {p}")
