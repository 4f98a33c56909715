#!/usr/bin/env bash
# The README's main command: set up, then run the embedded default (no hardware needed).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/camnet demo --scenario ring6 --out out/demo --ui "$@"
