#!/usr/bin/env bash
# Create .venv and install camnet with the exact versions in requirements.lock and requirements-nodeps.lock
# (idempotent: a stamp of the lock files and pyproject.toml skips the install when nothing changed).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
stamp=$(cat requirements.lock requirements-nodeps.lock pyproject.toml | sha256sum | cut -d' ' -f1)
if [ "$(cat .venv/.camnet-installed 2>/dev/null)" != "$stamp" ] || [ ! -x .venv/bin/camnet ]; then
    echo "setting up .venv (requirements.lock + editable camnet) ..." >&2
    # opencv-contrib-python-headless replaces opencv-python-headless: both install cv2, one must go
    if .venv/bin/python -m pip show -q opencv-python-headless >/dev/null 2>&1; then
        .venv/bin/python -m pip uninstall -y -q opencv-python-headless
    fi
    .venv/bin/python -m pip install -q --disable-pip-version-check -r requirements.lock
    # test readers whose declared dependencies would replace the headless cv2 (see requirements-nodeps.lock)
    .venv/bin/python -m pip install -q --disable-pip-version-check --no-deps -r requirements-nodeps.lock
    .venv/bin/python -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e . 2>/dev/null \
        || .venv/bin/python -m pip install --disable-pip-version-check --no-deps --no-build-isolation -e .
    # the bundle adjuster's compiled kernels, once (numba caches them next to camnet/calib/ba_kernels.py)
    .venv/bin/python -c "from camnet.calib.bundle import compile_kernels; compile_kernels()"
    echo "$stamp" > .venv/.camnet-installed
fi
