#!/usr/bin/env bash
# OSMesa (headless MuJoCo rendering) comes from Debian's libosmesa6.
# Installs it when missing and we are root; otherwise prints the one command to run.
set -euo pipefail
if ldconfig -p 2>/dev/null | grep -q 'libOSMesa\.so'; then
  exit 0
fi
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
  echo "installing libosmesa6 (OSMesa for offscreen rendering)" >&2
  DEBIAN_FRONTEND=noninteractive apt-get update -qq >/dev/null
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libosmesa6 >/dev/null
else
  echo "OSMesa is missing; run: sudo apt-get install -y libosmesa6" >&2
  exit 1
fi
