"""camnet as users install it: a wheel built from this checkout, installed into a fresh virtual environment and
run from a directory outside the checkout finds its packaged configs (scenarios, PTZ profiles, the radio model,
the example configs) and runs a scenario, a central solve and `camnet ptz models`.

Nothing is downloaded: the wheel is built with this environment's setuptools (``--no-build-isolation``,
``--no-index``) and installed without dependencies; the fresh environment sees this environment's installed
dependencies through a ``.pth`` line (a directory added that way has its own ``.pth`` files ignored, so the
editable install's finder, which maps camnet to the checkout, is not loaded). The test checks that camnet,
camnet.configs and camnet.drivers come from the fresh environment's site-packages and that no entry of its
``sys.path`` is inside the checkout. The installed bundle adjuster compiles its numba kernels on first use
(seconds), as it does for a user.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
# what the wheel is built from: pyproject.toml's packages (camnet, drivers -> camnet.drivers, configs ->
# camnet.configs) and the readme it names
SOURCES = ("pyproject.toml", "README.md", "camnet", "drivers", "configs")


def _run(argv: list[str], cwd: Path, env: dict[str, str], timeout_s: float = 120.0) -> str:
    r = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout_s)
    assert r.returncode == 0, f"{argv} exited {r.returncode}:\n{r.stdout}\n{r.stderr}"
    return r.stdout


def _config_files() -> set[str]:
    """Every file of the checkout's configs/ but its package marker, relative to it."""
    root = REPO / "configs"
    return {p.relative_to(root).as_posix() for p in root.rglob("*")
            if p.is_file() and "__pycache__" not in p.parts and p.suffix not in (".py", ".pyc")}


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(fresh venv's python, its bin/, its site-packages, a working directory outside the checkout, env)."""
    tmp = tmp_path_factory.mktemp("wheel")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP")}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"

    # build from a copy: an in-tree build leaves build/ and camnet.egg-info/ in the checkout
    src = tmp / "src"
    for name in SOURCES:
        p = REPO / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            src.mkdir(exist_ok=True)
            shutil.copy2(p, src / name)
    dist = tmp / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "--no-index",
          "-w", str(dist), str(src)], tmp, env)
    (wheel,) = dist.glob("camnet-*.whl")

    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp, env)
    py = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps", "--no-index", str(wheel)],
         tmp, env)
    site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp, env).strip())
    deps = sorted({sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]})
    (site / "camnet-test-dependencies.pth").write_text("".join(f"{d}\n" for d in deps))
    cwd = tmp / "work"
    cwd.mkdir()
    return py, venv / "bin", site, cwd, env, wheel


@pytest.mark.slow
def test_the_wheel_holds_every_module_and_every_packaged_config(installed):
    import zipfile

    *_, wheel = installed
    names = zipfile.ZipFile(wheel).namelist()
    prefix = "camnet/configs/"
    in_wheel = {n[len(prefix):] for n in names if n.startswith(prefix) and not n.endswith(".py")}
    assert in_wheel == _config_files()
    # every module of the checkout, at its installed name (drivers/ -> camnet/drivers/, configs/ -> camnet/configs/)
    modules = {f"{'' if top == 'camnet' else 'camnet/'}{p.relative_to(REPO).as_posix()}"
               for top in ("camnet", "drivers", "configs") for p in (REPO / top).rglob("*.py")}
    assert modules - set(names) == set()
    assert "camnet/ui/static/index.html" in names


@pytest.mark.slow
def test_camnet_is_imported_from_the_fresh_environment_not_the_checkout(installed):
    py, _, site, cwd, env, _ = installed
    probe = ("import json, sys, camnet, camnet.configs, camnet.drivers, camnet.packaged; "
             "print(json.dumps({'camnet': camnet.__file__, 'drivers': camnet.drivers.__file__, "
             "'configs': str(camnet.packaged.packaged_root()), 'path': sys.path, "
             "'finders': [repr(f) for f in sys.meta_path]}))")
    got = json.loads(_run([str(py), "-c", probe], cwd, env))
    for key in ("camnet", "drivers", "configs"):
        assert Path(got[key]).resolve().is_relative_to(site.resolve()), (key, got[key])
    # the dependencies' site-packages may be inside the checkout (scripts/setup.sh makes .venv there): it holds
    # no camnet but the editable install's finder, which the .pth rule keeps unloaded (checked below)
    repo = REPO.resolve()
    deps = {Path(d).resolve() for d in (sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"])}
    inside = [p for p in got["path"] if p and Path(p).resolve().is_relative_to(repo) and Path(p).resolve() not in deps]
    assert inside == [], inside
    assert not any("editable" in f.lower() for f in got["finders"]), got["finders"]


@pytest.mark.slow
def test_a_scenario_a_solve_and_the_ptz_models_from_the_installed_command(installed):
    py, bin_dir, _, cwd, env, _ = installed
    camnet = str(bin_dir / "camnet")
    scenario = tomllib.loads((REPO / "configs" / "scenarios" / "tiny8.toml").read_text())

    listed = _run([camnet, "sim", "list"], cwd, env)
    assert {line.split()[0] for line in listed.splitlines()} == {
        Path(n).stem for n in _config_files() if n.startswith("scenarios/")}

    _run([camnet, "sim", "scenario", "tiny8", "--seed", "0", "--out", "tiny8"], cwd, env)
    out = cwd / "tiny8"
    _run([camnet, "calibrate", "solve", "--observations", str(out / "observations.csv"), "--intrinsics",
          str(out / "intrinsics.json"), "--wand-length", str(scenario["wand"]["length_m"]),
          "-o", str(out / "calibration.json")], cwd, env, timeout_s=180.0)
    _run([camnet, "calibrate", "score", str(out / "ground_truth.json"), str(out / "calibration.json"),
          "--json", str(out / "score.json")], cwd, env)
    s = json.loads((out / "score.json").read_text())
    # tiny8 (8 cameras, 0.5 px noise, 40 s of wand) solves to about 5 mm and 0.06° of the truth, per-camera
    # σ 4-7 mm: 3× that is a solve that went wrong
    assert s["translation_rmse_m"] < 0.02 and s["rotation_rmse_deg"] < 0.2, s

    models = _run([camnet, "ptz", "models"], cwd, env)
    expected = {Path(n).stem for n in _config_files() if n.startswith("ptz/")}
    assert len(expected) == 3 and {line.split()[0] for line in models.splitlines()} == expected

    # the radio model's default is the packaged configs/radio.toml
    radio = json.loads(_run([str(py), "-c", "import dataclasses, json; from camnet.transport.memory import "
                             "load_radio_config; print(json.dumps(dataclasses.asdict(load_radio_config())))"],
                            cwd, env))
    raw = tomllib.loads((REPO / "configs" / "radio.toml").read_text())
    assert radio == pytest.approx({**raw["radio"], **raw["energy"]})


@pytest.mark.slow
def test_the_example_configs_copy_out_and_load(installed):
    py, bin_dir, _, cwd, env, _ = installed
    camnet = str(bin_dir / "camnet")
    wrote = _run([camnet, "configs", "copy", ".", "mine"], cwd, env)
    assert len(wrote.splitlines()) == len(_config_files())
    for name in _config_files():
        assert (cwd / "mine" / name).read_bytes() == (REPO / "configs" / name).read_bytes(), name
    load = ("import sys; from camnet.daemon import load_daemon_config; c = load_daemon_config(sys.argv[1]); "
            "print(c.zenoh_config)")
    zenoh_file = _run([str(py), "-c", load, "mine/node.example.toml"], cwd, env).strip()
    assert Path(cwd, zenoh_file).resolve() == (cwd / "mine" / "zenoh" / "router-lan.json5").resolve()
