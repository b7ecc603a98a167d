#!/usr/bin/env bash
# Make sure Debian's headless-capable Chromium is at /usr/bin/chromium (tests/test_browser.py drives it
# with Playwright). Idempotent: prints the path and exits 0 when it is there already.
#   root + apt-get: installs the `chromium` package (no recommends: no desktop bits, ~300 MB);
#   otherwise:      prints the apt-get line to run and exits 1, so the caller can skip with that reason.
set -euo pipefail
CHROMIUM=/usr/bin/chromium
if [ -x "$CHROMIUM" ]; then
  echo "$CHROMIUM"
  exit 0
fi
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  echo "[ensure_chromium] installing Debian's chromium package" >&2
  export DEBIAN_FRONTEND=noninteractive
  # The package lists may be missing or stale on a fresh machine; the update is what finds chromium.
  apt-get update -qq >&2 || true
  apt-get install -y -qq --no-install-recommends chromium fonts-liberation >/dev/null
  [ -x "$CHROMIUM" ] || { echo "[ensure_chromium] apt-get ran but $CHROMIUM is still missing" >&2; exit 1; }
  echo "$CHROMIUM"
else
  echo "chromium is missing; run:  sudo apt-get install -y --no-install-recommends chromium" >&2
  exit 1
fi
