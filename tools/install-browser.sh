#!/bin/sh
# Install what the console browser tests (pytest -m browser) need:
# Debian's Chromium at /usr/bin/chromium, driven by Playwright (already a dev dependency;
# Playwright's own browser download is NOT used: the tests pass executablePath).
# Usage (as root, or with sudo): tools/install-browser.sh
set -eu
if [ -x /usr/bin/chromium ]; then
    echo "chromium already installed: $(/usr/bin/chromium --version 2>/dev/null || echo present)"
    exit 0
fi
SUDO=""
if [ "$(id -u)" != "0" ]; then SUDO="sudo"; fi
$SUDO apt-get update
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y --no-install-recommends \
    chromium fonts-dejavu-core
/usr/bin/chromium --version
