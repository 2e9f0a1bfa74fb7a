#!/usr/bin/env bash
# Installs what pgcem needs on a fresh Debian machine (idempotent, quiet when all is there):
# MuJoCo 2.2.2 (libmujoco-dev, plus libmujoco-samples for mujoco-compile) and the font
# libraries plotters uses for PNG text.
#
#   bash deploy/setup.sh --mujoco4              also the opt-in MuJoCo 4.1 engine (docs/mujoco4.md):
#                                               .venv-mujoco4/ with PyPI's mujoco-core==4.1.0 wheel
#                                               (libmujoco.so.4.1.0, its headers, the Python bindings)
#   bash deploy/setup.sh --mujoco4 --print-dir  only print the folder of libmujoco.so.4.1.0
#                                               (what PGCEM_MUJOCO4_DIR may point to)
#   bash deploy/setup.sh --plant                also .venv-plant/ (or $PGCEM_PLANT_VENV) with PyPI's
#                                               mujoco, eclipse-zenoh and numpy for the reference
#                                               plant deploy/plant.py (docs/realtime.md)
# The venv goes to $PGCEM_MUJOCO4_VENV if set, else .venv-mujoco4/ in the repository.
set -euo pipefail
mujoco4=0
print_dir=0
plant=0
for arg in "$@"; do
  case "$arg" in
    --mujoco4) mujoco4=1 ;;
    --print-dir) print_dir=1 ;;
    --plant) plant=1 ;;
    *) echo "setup: unknown option $arg (known: --mujoco4, --print-dir, --plant)" >&2; exit 64 ;;
  esac
done
MUJOCO4_VERSION=4.1.0
venv="${PGCEM_MUJOCO4_VENV:-$(cd "$(dirname "$0")/.." && pwd)/.venv-mujoco4}"
mujoco4_dir() {
  local d
  for d in "$venv"/lib/python3*/site-packages/mujoco; do
    [ -f "$d/libmujoco.so.$MUJOCO4_VERSION" ] && { echo "$d"; return 0; }
  done
  return 1
}
if [ "$mujoco4" = 1 ] && [ "$print_dir" = 1 ]; then
  mujoco4_dir || { echo "setup: no MuJoCo $MUJOCO4_VERSION in $venv (run bash deploy/setup.sh --mujoco4)" >&2; exit 1; }
  exit 0
fi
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

if [ "$mujoco4" = 1 ]; then
  if ! mujoco4_dir >/dev/null; then
    if ! python3 -c 'import ensurepip, venv' >/dev/null 2>&1; then
      echo "setup: installing python3-venv" >&2
      SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
      $SUDO apt-get update -qq
      DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq python3-venv >/dev/null
    fi
    echo "setup: installing MuJoCo $MUJOCO4_VERSION (PyPI mujoco-core) into $venv" >&2
    [ -x "$venv/bin/pip" ] || python3 -m venv "$venv"
    "$venv/bin/pip" install -q --disable-pip-version-check "mujoco-core==$MUJOCO4_VERSION"
  fi
  dir="$(mujoco4_dir)" || { echo "setup: mujoco-core installed no libmujoco.so.$MUJOCO4_VERSION under $venv" >&2; exit 1; }
  [ -f "$dir/include/mujoco/mujoco.h" ] || { echo "setup: $dir has no include/mujoco/mujoco.h" >&2; exit 1; }
fi

if [ "$plant" = 1 ]; then
  # Pinned: the reference plant is checked against these versions.
  plant_venv="${PGCEM_PLANT_VENV:-$(cd "$(dirname "$0")/.." && pwd)/.venv-plant}"
  plant_pkgs=(mujoco==4.1.0 eclipse-zenoh==1.10.2 numpy)
  if ! "$plant_venv/bin/python" -c 'import mujoco, zenoh, numpy; assert mujoco.__version__ == "4.1.0"' 2>/dev/null; then
    echo "setup: installing ${plant_pkgs[*]} (PyPI) into $plant_venv for deploy/plant.py" >&2
    [ -x "$plant_venv/bin/pip" ] || python3 -m venv "$plant_venv"
    "$plant_venv/bin/pip" install -q --disable-pip-version-check "${plant_pkgs[@]}"
  fi
fi

# deploy/read_mcap.py (and the fault tests that run it) need the Python mcap package; best effort.
if command -v python3 >/dev/null && ! python3 -c 'import mcap' 2>/dev/null; then
  python3 -m pip install -q mcap >/dev/null 2>&1 || echo "setup: could not install the Python mcap package (pip install mcap)" >&2
fi
