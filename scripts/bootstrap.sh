#!/usr/bin/env bash
# Set up beltgrasp on a fresh Debian/Ubuntu machine and run one job.
#
#   scripts/bootstrap.sh demo [ARGS...]   set up, then run the main job (beltgrasp's default demo)
#   scripts/bootstrap.sh test [ARGS...]   set up, then run lint, type checks and the test suite
#
# Both create or refresh ./.venv and install the Debian packages that headless rendering needs
# (EGL on Mesa) when they are missing. Nothing is downloaded beyond the package registries.
set -euo pipefail
cd "$(dirname "$0")/.."

mode="${1:-demo}"
shift || true

debian_packages=(libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libusb-1.0-0)

ensure_debian_packages() {
  command -v dpkg-query >/dev/null 2>&1 || {
    echo "bootstrap: not a Debian/Ubuntu system; make sure EGL (Mesa) and libusb-1.0 are installed." >&2
    return 0
  }
  local missing=()
  for p in "${debian_packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  echo "bootstrap: installing Debian packages for headless rendering: ${missing[*]}"
  local sudo=()
  if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
      sudo=(sudo -n)
    else
      echo "bootstrap: cannot install ${missing[*]}: not root and no password-less sudo." >&2
      echo "bootstrap: ask an administrator to run: apt-get install -y ${missing[*]}" >&2
      echo "bootstrap: continuing; rendering will fail until they are installed." >&2
      return 0
    fi
  fi
  "${sudo[@]}" apt-get update -qq
  DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq "${missing[@]}" >/dev/null
}

ensure_venv() {
  local python="${PYTHON:-python3}"
  if [ ! -x .venv/bin/python ]; then
    echo "bootstrap: creating .venv with $($python --version)"
    "$python" -m venv .venv
  fi
  # Re-install only when the project description changed since the last install.
  local stamp=.venv/.beltgrasp-installed
  if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
    echo "bootstrap: installing beltgrasp and its dependencies into .venv (first run takes a minute)"
    .venv/bin/python -m pip install -q --upgrade pip
    # real: the cell's device libraries, which the World conformance suite exercises on local stand-ins.
    .venv/bin/python -m pip install -q -e ".[dev,real]"
    touch "$stamp"
  fi
}

ensure_debian_packages
ensure_venv
export MUJOCO_GL="${MUJOCO_GL:-egl}"
export PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-egl}"

case "$mode" in
  demo)
    exec .venv/bin/beltgrasp demo "$@"
    ;;
  test)
    .venv/bin/ruff check src tests benchmarks
    .venv/bin/ruff format --check src tests benchmarks
    .venv/bin/mypy
    # Layering: each package imports only those below it, no import cycles (pyproject.toml).
    .venv/bin/lint-imports --no-cache
    # The whole fast suite also keeps the task cycle and its judge covered (at least 85%).
    cov=()
    [ $# -eq 0 ] && cov=(--cov=beltgrasp.pipeline --cov=beltgrasp.experiments.episode
      --cov=beltgrasp.experiments.judge --cov-report=json:.coverage.json --cov-report=)
    # pytest exits 5 when it collected no test: that is a failure here, not a pass.
    set +e
    # The slowest tests are listed, so a CI that grows past its 20 minutes says where.
    .venv/bin/python -m pytest -m "not slow" --durations=15 "${cov[@]}" "$@"
    rc=$?
    set -e
    if [ "$rc" -eq 5 ]; then
      echo "bootstrap: pytest collected no tests; failing." >&2
      exit 1
    fi
    [ "$rc" -ne 0 ] && exit "$rc"
    if [ ${#cov[@]} -gt 0 ]; then
      .venv/bin/python scripts/check_coverage.py .coverage.json 85 \
        src/beltgrasp/pipeline src/beltgrasp/experiments/episode.py src/beltgrasp/experiments/judge.py
    fi
    ;;
  *)
    echo "usage: scripts/bootstrap.sh demo|test [ARGS...]" >&2
    exit 2
    ;;
esac
