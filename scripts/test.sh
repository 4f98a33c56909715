#!/usr/bin/env bash
# The README's test command: set up (with the browser the page's test drives), lint, run the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/browser.sh  # chromium for the operator page's browser test (not needed by the demo)
.venv/bin/ruff check .
exec .venv/bin/python -m pytest -q "$@"
