"""The configuration files that ship with camnet: scenarios, PTZ profiles, the radio model and the example
configs (docs/configs.md).

They are the repository's ``configs/`` folder, installed as the package data of ``camnet.configs``
(pyproject.toml maps the folder, as it maps ``drivers/`` to ``camnet.drivers``), so a wheel, an editable
install and a checkout read the same files, through importlib.resources. A checkout on ``sys.path`` without an
install that maps ``camnet.configs`` reads the ``configs/`` folder next to the package.
"""

from __future__ import annotations

from importlib.resources import files
from importlib.resources.abc import Traversable
from pathlib import Path

from camnet.errors import InputError


def packaged_root() -> Traversable:
    """The folder of the packaged configs (``configs/`` of the repository)."""
    try:
        return files("camnet.configs")
    except ModuleNotFoundError:
        checkout = Path(__file__).resolve().parents[1] / "configs"
        if (checkout / "__init__.py").is_file():
            return checkout
        raise


def packaged_file(*parts: str) -> Traversable:
    """A file or folder of the packaged configs, e.g. ``packaged_file("scenarios", "cube50.toml")``."""
    return packaged_root().joinpath(*parts)


def packaged_names(folder: str, suffix: str = ".toml") -> list[str]:
    """The names, without ``suffix``, of the files in one folder of the packaged configs, sorted."""
    d = packaged_file(folder)
    if not d.is_dir():
        return []
    return sorted(p.name.removesuffix(suffix) for p in d.iterdir() if p.is_file() and p.name.endswith(suffix))


def packaged_listing() -> list[str]:
    """Every packaged config file as a path relative to the root (``scenarios/cube50.toml``), sorted."""

    def walk(d: Traversable, prefix: str) -> list[str]:
        out: list[str] = []
        for p in d.iterdir():
            if p.is_dir():
                if p.name != "__pycache__":
                    out += walk(p, f"{prefix}{p.name}/")
            elif not p.name.endswith((".py", ".pyc")):
                out.append(f"{prefix}{p.name}")
        return out

    return sorted(walk(packaged_root(), ""))


def copy_packaged(name: str, dest: Path | None = None, *, force: bool = False) -> list[Path]:
    """Copy one packaged file, every file of a packaged folder (``scenarios``) or all of them (``.``) to ``dest``:
    a file path, or a directory the file(s) go into, keeping their relative paths (a node config's
    ``zenoh/router-lan.json5`` still resolves). Default ``dest``: the name's last part (``configs`` for all) in
    the working directory. Refuses to overwrite an existing file unless ``force``. The paths written."""
    name = name.strip("/")
    listing = packaged_listing()
    if name in ("", "."):
        name, rel = "configs", {n: n for n in listing}
    elif name in listing:
        rel = {name: None}  # a file
    else:
        rel = {n: n[len(name) + 1:] for n in listing if n.startswith(f"{name}/")}
    if not rel:
        raise InputError(f"no packaged config {name!r}; `camnet configs list` shows them", where="NAME")
    dest = Path(Path(name).name) if dest is None else dest
    targets = {n: (dest / Path(n).name if dest.is_dir() else dest) if r is None else dest / r for n, r in rel.items()}
    existing = [t for t in targets.values() if t.exists()]
    if existing and not force:
        raise InputError(f"{existing[0]} exists; give --force to overwrite it", where="DEST")
    for n, t in targets.items():
        t.parent.mkdir(parents=True, exist_ok=True)
        t.write_bytes(packaged_file(*n.split("/")).read_bytes())
    return list(targets.values())
