#!/usr/bin/env bash
# Debian's chromium and chromedriver for the operator page's browser test (tests/daemon/test_ui_browser.py,
# docs/ui.md). Nothing to do where both are installed; else apt-get installs them (root needed).
set -euo pipefail
if [ -x /usr/bin/chromium ] && [ -x /usr/bin/chromedriver ]; then
    exit 0
fi
if [ "$(id -u)" != 0 ]; then
    echo "the browser test needs Debian's chromium and chromium-driver: sudo apt-get install -y chromium chromium-driver" >&2
    exit 1
fi
echo "installing chromium and chromium-driver (apt-get) for the browser test ..." >&2
apt-get update -qq
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >/dev/null
