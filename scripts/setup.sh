#!/usr/bin/env bash
# Idempotent setup: system packages (Chromium for browser tests, EGL/Mesa for MuJoCo rendering,
# ffmpeg-free: imageio-ffmpeg ships its own), then .venv from environment.lock, then the project.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null 2>&1 || PYTHON=python3

need_apt=()
command -v chromium >/dev/null 2>&1 || need_apt+=(chromium)
[ -e /usr/lib/x86_64-linux-gnu/libEGL.so.1 ] || [ -e /usr/lib/aarch64-linux-gnu/libEGL.so.1 ] || need_apt+=(libegl1 libgl1 libgles2)
[ -e /usr/lib/x86_64-linux-gnu/libOSMesa.so.8 ] || [ -e /usr/lib/aarch64-linux-gnu/libOSMesa.so.8 ] || need_apt+=(libosmesa6)
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: installing system packages: ${need_apt[*]}"
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need_apt[@]}" libegl-mesa0 libgl1-mesa-dri >/dev/null
fi

stamp=.venv/.lock-installed
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $("$PYTHON" --version)"
  "$PYTHON" -m venv .venv
fi
if [ ! -f "$stamp" ] || ! cmp -s environment.lock "$stamp"; then
  echo "setup: installing environment.lock into .venv"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -r environment.lock
  cp environment.lock "$stamp"
fi
.venv/bin/python -m pip install -q --no-deps --no-build-isolation -e .
