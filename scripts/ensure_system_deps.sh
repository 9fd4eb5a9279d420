#!/usr/bin/env bash
# System libraries the venv's wheels load at run time, from Debian packages:
#  - OSMesa (headless MuJoCo rendering): libosmesa6.
#  - FFmpeg's shared libraries (libavutil, libavcodec, libavformat, libavdevice, libavfilter,
#    libswscale, libswresample): torchcodec, lerobot's default video decoder, ships no FFmpeg of its
#    own and dlopens libavutil.so.56..60 (FFmpeg 4..8); Debian's `ffmpeg` package brings the
#    libraries of the distribution's FFmpeg (bookworm: 5.1, libavutil.so.57).
# Installs what is missing when we are root; otherwise prints the one command to run.
# With the venv's python as $1, checks afterwards that torchcodec loads.
set -euo pipefail
PY="${1:-}"
missing=()
why=()
if ! ldconfig -p 2>/dev/null | grep -q 'libOSMesa\.so'; then
  missing+=(libosmesa6)
  why+=("OSMesa for offscreen rendering")
fi
if ! ldconfig -p 2>/dev/null | grep -Eq 'libavutil\.so\.(56|57|58|59|60) '; then
  missing+=(ffmpeg)
  why+=("FFmpeg libraries for torchcodec")
fi
if [ "${#missing[@]}" -gt 0 ]; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
    (IFS=";"; echo "installing ${missing[*]} (${why[*]})" >&2)
    DEBIAN_FRONTEND=noninteractive apt-get update -qq >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  else
    echo "system libraries missing; run: sudo apt-get install -y ${missing[*]}" >&2
    exit 1
  fi
fi
if [ -n "$PY" ] && ! "$PY" -c "import torchcodec.decoders" 2>/dev/null; then
  echo "torchcodec cannot load the FFmpeg libraries ($(ldconfig -p | grep -o 'libavutil\.so\.[0-9]*' | sort -u | tr '\n' ' '|| true)found);" \
       "run: $PY -c 'import torchcodec.decoders' to see why" >&2
  exit 1
fi
