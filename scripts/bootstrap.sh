#!/usr/bin/env bash
# One-step set-up of a tplat checkout: venv with pinned ROS 2 Kilted wheels and
# Python deps, CMake-prefix fix for the wheels, editable install of the Python
# packages (gives the `tplat` command), colcon build of ros2_ws, and hooks that
# make the built tplat_msgs importable from the venv without sourcing.
# Idempotent: each stage is skipped while the inputs it depends on are unchanged.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
WS="$ROOT/ros2_ws"
PY_BIN="${TPLAT_PYTHON:-}"
log() { printf '[bootstrap] %s\n' "$*"; }

hash_of() { cat "$@" 2>/dev/null | sha256sum | cut -c1-32; }

# --- 1. interpreter: the ROS 2 Kilted wheels are built for CPython 3.11 -------
if [[ -z "$PY_BIN" ]]; then
  for cand in python3.11 python3; do
    if command -v "$cand" >/dev/null && "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
      PY_BIN="$(command -v "$cand")"; break
    fi
  done
fi
if [[ -z "$PY_BIN" ]]; then
  echo "bootstrap: CPython 3.11 is required (the ROS 2 Kilted wheels on PyPI are cp311); set TPLAT_PYTHON" >&2
  exit 1
fi

# --- 2. venv with pinned dependencies ----------------------------------------
REQ_HASH="$(hash_of "$ROOT/requirements.txt" "$ROOT/scripts/fix_ros_cmake_prefixes.py")"
if [[ ! -x "$VENV/bin/python" || "$(cat "$VENV/.tplat-req" 2>/dev/null)" != "$REQ_HASH" ]]; then
  log "creating venv and installing pinned dependencies (first run: ~1 min)"
  [[ -x "$VENV/bin/python" ]] || "$PY_BIN" -m venv "$VENV"
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -r "$ROOT/requirements.txt"
  "$VENV/bin/python" "$ROOT/scripts/fix_ros_cmake_prefixes.py"
  echo "$REQ_HASH" > "$VENV/.tplat-req"
  rm -f "$VENV/.tplat-editable" "$WS/install/.tplat-build"
fi

# --- 3. editable install of the Python packages (console command `tplat`) ----
ED_HASH="$(hash_of "$ROOT"/src/tplat_*/setup.py "$ROOT"/src/tplat_*/setup.cfg)"
if [[ "$(cat "$VENV/.tplat-editable" 2>/dev/null)" != "$ED_HASH" ]]; then
  log "installing tplat_sensing and tplat_sim (editable)"
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation \
    -e "$ROOT/src/tplat_sensing" -e "$ROOT/src/tplat_sim"
  echo "$ED_HASH" > "$VENV/.tplat-editable"
fi

# The ament_python setup.cfg puts console scripts in $VENV/lib/<package> (the layout `ros2 run`
# expects), so the user's `tplat` command is written to $VENV/bin here.
TPLAT_CMD="$VENV/bin/tplat"
TPLAT_TEXT="#!/usr/bin/env bash
# The tplat command, written by scripts/bootstrap.sh.
exec \"$VENV/bin/python\" -m tplat_sensing.cli \"\$@\""
if [[ ! -x "$TPLAT_CMD" || "$(cat "$TPLAT_CMD" 2>/dev/null)" != "$TPLAT_TEXT" ]]; then
  printf '%s\n' "$TPLAT_TEXT" > "$TPLAT_CMD"
  chmod +x "$TPLAT_CMD"
fi

# --- 4. colcon build of the workspace ------------------------------------------
BUILD_HASH="$(cd "$ROOT" && find src -type f \( -name '*.msg' -o -name 'CMakeLists.txt' -o -name 'package.xml' \
  -o -name 'setup.py' -o -name 'setup.cfg' \) | sort | xargs cat | sha256sum | cut -c1-32)"
if [[ ! -d "$WS/install/tplat_msgs" || "$(cat "$WS/install/.tplat-build" 2>/dev/null)" != "$BUILD_HASH" ]]; then
  log "colcon build (ros2_ws)"
  (
    cd "$WS"
    export PATH="$VENV/bin:$PATH" AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
    colcon --log-base "$WS/log" build --build-base "$WS/build" --install-base "$WS/install" \
      --cmake-args -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF > "$WS/log-colcon.txt" 2>&1 \
      || { tail -40 "$WS/log-colcon.txt" >&2; echo "bootstrap: colcon build failed (full log: $WS/log-colcon.txt)" >&2; exit 1; }
  )
  # Make the generated message package importable from the venv without sourcing:
  # its Python package via a .pth, its shared libraries via $VENV/lib, which the
  # ROS wheels' bootstrapper puts on LD_LIBRARY_PATH.
  SITE="$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
  echo "$WS/install/tplat_msgs/lib/python3.11/site-packages" > "$SITE/tplat_ws.pth"
  for so in "$WS"/install/tplat_msgs/lib/*.so; do ln -sfn "$so" "$VENV/lib/$(basename "$so")"; done
  echo "$BUILD_HASH" > "$WS/install/.tplat-build"
fi
# --- 5. numba's on-disk kernel cache ---------------------------------------------
# Compiling from cold takes over a minute of CPU; a node that compiled on its first data
# would stall its callbacks or outlast the hardware node's wait for subscribers. Numba keeps
# the cache beside the sources (__pycache__) and reloads it in well under a second.
# Numba checks a cached function against its own source file only: a caller whose file did
# not change keeps the machine code of a callee that did (an edited kernel, other fast-math
# flags). So when any source that uses numba changes, every cache file goes first.
JIT_HASH="$(cd "$ROOT" && grep -rlE --include='*.py' 'numba|njit' src | sort | xargs cat | sha256sum | cut -c1-32)"
if [[ "$(cat "$VENV/.tplat-jit-sources" 2>/dev/null)" != "$JIT_HASH" ]]; then
  find "$ROOT/src" -path '*/__pycache__/*' \( -name '*.nbi' -o -name '*.nbc' \) -delete
  rm -f "$VENV/.tplat-kernels"  # and they are compiled again below
  echo "$JIT_HASH" > "$VENV/.tplat-jit-sources"
fi
KERN_HASH="$(cd "$ROOT" && find src -name '*.py' -not -path '*/ros/*' | sort | xargs cat scripts/warm_kernels.py | sha256sum | cut -c1-32)"
if [[ "$(cat "$VENV/.tplat-kernels" 2>/dev/null)" != "$KERN_HASH" ]]; then
  log "compiling the numba kernels into their cache (first run: ~1 min)"
  "$VENV/bin/python" "$ROOT/scripts/warm_kernels.py"
  echo "$KERN_HASH" > "$VENV/.tplat-kernels"
fi
# --- 5b. the ahead-of-time build of the replay's and the sensing node's kernels --------------
# Importing numba and loading its registries is 0.65 s of every process that runs a kernel; with
# this build (tplat_sensing/aot.py, about 45 s; it carries a digest of its sources and this CPU)
# a replay or a sensing node never imports numba. A stale build is not used, so this only saves time.
if AOT_OUT="$("$VENV/bin/python" -m tplat_sensing.aot --if-stale 2>&1)"; then
  log "$AOT_OUT"
else
  printf '%s\n' "$AOT_OUT" | tail -5 >&2
  log "warning: the ahead-of-time build failed; the kernels run on numba (0.65 s more start-up per process)"
fi
# --- 6. byte code ----------------------------------------------------------------------
# Python does not write .pyc files where PYTHONDONTWRITEBYTECODE is set (as on this project's
# machines), and then compiles every tplat module from source at each start: 0.16 s of a replay's
# 0.8-1.1 s start-up. compileall writes them regardless and skips the files that are up to date.
"$VENV/bin/python" -m compileall -q "$ROOT/src" > /dev/null
log "ready ($VENV, $WS/install)"
