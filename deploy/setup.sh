#!/usr/bin/env bash
# Installs what pgcem needs on a fresh Debian machine (idempotent, quiet when all is there):
# MuJoCo 2.2.2 (libmujoco-dev, plus libmujoco-samples for mujoco-compile) and the font
# libraries plotters uses for PNG text.
set -euo pipefail
need=()
dpkg -s libmujoco-dev >/dev/null 2>&1 || need+=(libmujoco-dev)
dpkg -s libmujoco-samples >/dev/null 2>&1 || need+=(libmujoco-samples)
dpkg -s libfontconfig1-dev >/dev/null 2>&1 || need+=(libfontconfig1-dev)
dpkg -s libfreetype-dev >/dev/null 2>&1 || need+=(libfreetype-dev)
dpkg -s fonts-dejavu-core >/dev/null 2>&1 || need+=(fonts-dejavu-core)
if [ ${#need[@]} -gt 0 ]; then
  echo "setup: installing ${need[*]}" >&2
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
fi
command -v cargo >/dev/null || { echo "setup: cargo not found (install Rust with rustup)" >&2; exit 1; }
# deploy/read_mcap.py (and the fault tests that run it) need the Python mcap package; best effort.
if command -v python3 >/dev/null && ! python3 -c 'import mcap' 2>/dev/null; then
  python3 -m pip install -q mcap >/dev/null 2>&1 || echo "setup: could not install the Python mcap package (pip install mcap)" >&2
fi
