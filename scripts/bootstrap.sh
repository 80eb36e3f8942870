#!/usr/bin/env bash
# Create (or reuse) the project's virtual environment and make it the active one.
# Source this file: `source scripts/bootstrap.sh`.
#   - With /opt/ros/jazzy present (a robot), ROS comes from apt: the venv sees the
#     system site-packages and only the non-ROS requirements are installed into it.
#   - Otherwise ROS 2 Jazzy comes from the pinned ros-jazzy-* wheels on PyPI.
# The venv is rebuilt when a requirements file changes (a stamp holds their hash).
set -e
GC_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
GC_VENV="${GC_VENV:-$GC_ROOT/.venv}"
GC_PYTHON="${GC_PYTHON:-python3}"

if [ -f /opt/ros/jazzy/setup.bash ]; then
  # shellcheck disable=SC1091
  set +u; source /opt/ros/jazzy/setup.bash; set -u 2>/dev/null || true
  GC_ROS_SOURCE=system
  GC_REQS=("$GC_ROOT/requirements.txt")
  GC_VENV_FLAGS=(--system-site-packages)
else
  GC_ROS_SOURCE=pypi
  GC_REQS=("$GC_ROOT/requirements.txt" "$GC_ROOT/requirements-ros.txt")
  GC_VENV_FLAGS=()
fi
stamp_want="$GC_ROS_SOURCE $(cat "${GC_REQS[@]}" "$GC_ROOT/setup.py" | sha256sum | cut -c1-16)"
stamp_file="$GC_VENV/.gyrocompass_stamp"
if [ ! -x "$GC_VENV/bin/python" ] || [ "$(cat "$stamp_file" 2>/dev/null)" != "$stamp_want" ]; then
  echo "[bootstrap] preparing $GC_VENV (ROS from $GC_ROS_SOURCE)" >&2
  "$GC_PYTHON" -m venv "${GC_VENV_FLAGS[@]}" "$GC_VENV"
  gc_pip() {  # quiet pip; drops the machine's noise about absent local index folders
    local log rc=0
    log=$(mktemp)
    "$GC_VENV/bin/python" -m pip -q --disable-pip-version-check "$@" >"$log" 2>&1 || rc=$?
    grep -vE "is ignored: it is neither a file nor a directory|BuildBackendWarning|warnings.warn|^ *$" "$log" >&2 || true
    rm -f "$log"
    return $rc
  }
  gc_pip install --upgrade pip
  for r in "${GC_REQS[@]}"; do gc_pip install -r "$r"; done
  gc_pip install --no-deps -e "$GC_ROOT"
  echo "$stamp_want" > "$stamp_file"
fi
# shellcheck disable=SC1091
source "$GC_VENV/bin/activate"
export GC_ROOT GC_ROS_SOURCE
