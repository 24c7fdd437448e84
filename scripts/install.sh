#!/usr/bin/env bash
# Sets up everything from a fresh clone: system packages (root: apt-get), .venv, Python packages.
# Idempotent: a second run only checks.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-python3}

need_sys=()
ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0' || need_sys+=(libusb-1.0-0)
ldconfig -p 2>/dev/null | grep -q 'libgomp.so.1' || need_sys+=(libgomp1)
# the browser viewer's tests drive Debian's Chromium (never a downloaded browser); only installed as root
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  command -v chromium >/dev/null || need_sys+=(chromium)
fi
if [ ${#need_sys[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "install: apt-get install ${need_sys[*]}"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${need_sys[@]}" >/dev/null \
      || { apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${need_sys[@]}" >/dev/null; }
  else
    echo "install: missing system packages: ${need_sys[*]} (Open3D needs libusb-1.0-0)." >&2
    echo "install: run as root, or: sudo apt-get install -y ${need_sys[*]}" >&2
    exit 1
  fi
fi

[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip >/dev/null 2>&1 || true
# torch first, pinned: on this platform it is served from local disk.
.venv/bin/python -m pip install -q torch==2.14.1 torchvision==0.29.1 2> >(grep -v '^WARNING: Location' >&2)
.venv/bin/python -m pip install -q -r requirements.txt -r requirements-dev.txt 2> >(grep -v '^WARNING: Location' >&2)
.venv/bin/python -m pip install -q --no-deps --no-build-isolation -e . 2> >(grep -v '^WARNING: Location' >&2)
.venv/bin/python -c "import torch, open3d, zarr, hydra, pipeline; print('install: ok (torch', torch.__version__, ', open3d', open3d.__version__, ')')"
