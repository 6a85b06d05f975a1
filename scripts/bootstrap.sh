# Source this file (". scripts/bootstrap.sh"): it makes the checkout ready to run and sets the
# environment. Idempotent: the venv is reinstalled only when requirements.txt (runtime) or
# requirements-dev.txt (tests, linters) changes and the
# workspace is rebuilt only when a package's layout (setup files, file list) changes; with
# nothing changed it returns in about a second. Bash only: other shells have no BASH_SOURCE, so the root
# would resolve to the wrong place (dash: '/', and a venv at /.venv).
if [ -z "${BASH_VERSION:-}" ]; then
  echo "scripts/bootstrap.sh: needs bash, this shell is not bash (run: bash -c '. scripts/bootstrap.sh && ...')" >&2
  return 1 2>/dev/null || exit 1
fi
_haps_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
_haps_venv="$_haps_root/.venv"
_haps_ws="$_haps_root/ros_ws"
_haps_python="${HAPS_PYTHON:-python3.11}"

_haps_hash() { sha256sum | cut -c1-16; }

if [ ! -x "$_haps_venv/bin/python" ]; then
  echo "[bootstrap] creating virtual environment in $_haps_venv" >&2
  "$_haps_python" -m venv "$_haps_venv" || return 1 2>/dev/null || exit 1
fi

# The stamp covers both files (docker/Dockerfile computes the same one in its dependency layer).
_haps_req_stamp="$(cat "$_haps_root/requirements.txt" "$_haps_root/requirements-dev.txt" | _haps_hash)"
if [ "$(cat "$_haps_venv/.requirements.stamp" 2>/dev/null)" != "$_haps_req_stamp" ]; then
  echo "[bootstrap] installing pinned requirements (first run takes about a minute)" >&2
  "$_haps_venv/bin/python" -m pip install --quiet --disable-pip-version-check \
      -r "$_haps_root/requirements.txt" -r "$_haps_root/requirements-dev.txt" > "$_haps_venv/pip-install.log" 2>&1 \
    || { grep -v "is ignored: it is neither" "$_haps_venv/pip-install.log" >&2
         echo "[bootstrap] pip install failed (log: $_haps_venv/pip-install.log)" >&2; return 1 2>/dev/null || exit 1; }
  echo "$_haps_req_stamp" > "$_haps_venv/.requirements.stamp"
fi

export VIRTUAL_ENV="$_haps_venv"
case ":$PATH:" in *":$_haps_venv/bin:$_haps_ws/install/bin:"*) ;; *)
  export PATH="$_haps_venv/bin:$_haps_ws/install/bin:$PATH" ;; esac
# Loopback unless the user chose otherwise (SUBNET for a multi-host graph), as every entry point does.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"

# The workspace layout: every file name under src plus the content of the packaging files.
_haps_ws_stamp="$( (cd "$_haps_ws/src" && find . -type f ! -name '*.pyc' ! -path '*/__pycache__/*' \
    ! -path '*.egg-info*' | sort && cat */setup.py */setup.cfg */package.xml) | _haps_hash)"
if [ "$(cat "$_haps_ws/install/.layout.stamp" 2>/dev/null)" != "$_haps_ws_stamp" ]; then
  echo "[bootstrap] building the workspace with colcon" >&2
  mkdir -p "$_haps_ws/install"
  # flock: two shells bootstrapping at once must not run two colcon builds into one prefix.
  (cd "$_haps_ws" && flock 9 && AMENT_PREFIX_PATH="$_haps_venv" colcon --log-base log build \
      --symlink-install --merge-install --event-handlers console_cohesion- summary- \
      > "$_haps_ws/colcon_build.log" 2>&1) 9>"$_haps_ws/.build.lock" \
    || { echo "[bootstrap] colcon build failed, see $_haps_ws/colcon_build.log" >&2; tail -30 "$_haps_ws/colcon_build.log" >&2; return 1 2>/dev/null || exit 1; }
  echo "$_haps_ws_stamp" > "$_haps_ws/install/.layout.stamp"
fi

# The user-facing commands on PATH: colcon puts console scripts in install/lib/<pkg>/; link only these
# three into install/bin (the node executables have generic names such as `planner`).
mkdir -p "$_haps_ws/install/bin"
for _haps_entry in haps_planner/haps-plan haps_bringup/haps-mission haps_bringup/haps-replay; do
  _haps_link="$_haps_ws/install/bin/${_haps_entry#*/}"
  [ "$(readlink "$_haps_link")" = "../lib/$_haps_entry" ] \
    || ln -sfn "../lib/$_haps_entry" "$_haps_link" 2>/dev/null \
    || [ "$(readlink "$_haps_link")" = "../lib/$_haps_entry" ] \
    || echo "[bootstrap] could not link $_haps_link" >&2
done
unset _haps_entry _haps_link

# What the colcon setup scripts would export, without their start-up cost.
export AMENT_PREFIX_PATH="$_haps_ws/install:$_haps_venv"
# --symlink-install puts each package's modules under build/<pkg> (a link to the source).
for _haps_pkg in "$_haps_ws"/src/*/; do
  _haps_pkg="$(basename "$_haps_pkg")"
  case ":${PYTHONPATH:-}:" in *":$_haps_ws/build/$_haps_pkg:"*) ;; *)
    export PYTHONPATH="$_haps_ws/build/$_haps_pkg${PYTHONPATH:+:$PYTHONPATH}" ;; esac
done
unset _haps_pkg
export HAPS_ROOT="$_haps_root"
unset _haps_root _haps_venv _haps_ws _haps_python _haps_req_stamp _haps_ws_stamp
