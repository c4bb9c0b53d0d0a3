#!/usr/bin/env bash
# make setup: everything `make test` and `make demo` need beyond cargo, installed idempotently.
#
# Steps (each prints what it does; a failure names the step):
#   1. apt       Debian packages in APT_PACKAGES, installed only when dpkg says they are missing.
#   2. venvs     Python environments with exact pins of every transitive package (setup/*.lock,
#                installed with --no-deps), cached under $RPX_CACHE by the lock file's hash and
#                symlinked into .rpx/.
#   3. models    Models extracted/converted by setup/convert_models.py into .rpx/models/ with
#                manifest.toml, cached by the hash of the locks + the script. The converters'
#                venv (convert.lock) is built only when they must run, and removed after.
#   4. sim       setup/sim.sh, if present (owned by the simulator work).
#   5. llm       setup/llm.sh: llama-cpp-python[server] (wheel compiled once, cached) + the
#                SmolLM2-135M GGUF for the KAT imitator's tests; writes .rpx/llm.env.
#
# Cache: ${RPX_CACHE:-$HOME/.cache/rpx}. A venv is not relocatable, so it is built at its final
# cache path and only counts as built once its `.complete` marker exists (an interrupted build is
# wiped and redone). Models are plain files: built in a temp dir, then renamed into place.
# Refresh a lock: build a venv from the *.in file, `pip freeze`, review, commit the new lock.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SETUP="$ROOT/setup"
RPX_DIR="$ROOT/.rpx"
CACHE="${RPX_CACHE:-$HOME/.cache/rpx}"
PYTHON="${RPX_PYTHON:-python3}"

# ---- Debian packages. Others may append to this list (one package per line). ----
APT_PACKAGES=(
    opencv-doc        # real test photos (handSrc.jpg, rubberwhale1/2.png)
    pkg-config
    g++               # llama.cpp's C++ build in setup/llm.sh (cmake and ninja come from setup/llm-build.lock)
    python3-venv      # for Debian's python3; pyenv's has venv built in
    socat             # pty pairs for the Robotiq Modbus RTU tests (tests/robot_robotiq.rs)
    ros-core          # rosmaster/roscore (ROS 1) for the Intera tests (robot/tests/intera_ros.rs, tests/executor_intera.rs)
)

STEP=init
trap 'echo "setup: FAILED in step \"$STEP\" (see the messages above)" >&2' ERR
step() { STEP="$1"; echo "setup[$1]: $2"; }

hash_of() { cat "$@" | sha256sum | cut -c1-16; }

# ---------------------------------------------------------------------------------------------
step apt "checking Debian packages"
missing=()
for pkg in "${APT_PACKAGES[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed"; then
        missing+=("$pkg")
    fi
done
if ((${#missing[@]})); then
    echo "setup[apt]: installing ${missing[*]}"
    SUDO=""; [[ $(id -u) -ne 0 ]] && SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
    # The downloaded .debs are not needed once installed; CI's disk is small.
    $SUDO apt-get clean
else
    echo "setup[apt]: all ${#APT_PACKAGES[@]} packages present"
fi

# ---------------------------------------------------------------------------------------------
step venvs "checking Python ($PYTHON)"
PYVER="$("$PYTHON" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
if [[ "$PYVER" != "3.11" ]]; then
    echo "setup[venvs]: need Python 3.11 (the locks are for it), $PYTHON is $PYVER; set RPX_PYTHON" >&2
    false
fi
mkdir -p "$CACHE" "$RPX_DIR"

# One setup at a time per cache (two checkouts may share it).
exec 9>"$CACHE/.lock"
flock 9

# make_venv NAME LOCKFILE -> prints the venv's cache path
make_venv() {
    local name="$1" lock="$2"
    local key; key="$(echo "$PYVER" | cat - "$lock" | sha256sum | cut -c1-16)"
    local dir="$CACHE/$name-$key"
    if [[ -f "$dir/.complete" ]]; then
        echo "setup[venvs]: $name cached ($dir)" >&2
    else
        echo "setup[venvs]: building $name from $(basename "$lock") into $dir (first time: large downloads)" >&2
        rm -rf "$dir"
        "$PYTHON" -m venv "$dir"
        "$dir/bin/python" -m pip install -q --no-deps --no-cache-dir --disable-pip-version-check -r "$lock"
        touch "$dir/.complete"
    fi
    ln -sfn "$dir" "$RPX_DIR/$name"
    echo "$dir"
}
PERC_VENV="$(make_venv venv-perception "$SETUP/perception.lock")"

# ---------------------------------------------------------------------------------------------
step models "checking converted models"
MODELS_KEY="$(hash_of "$SETUP/convert_models.py" "$SETUP/perception.lock" "$SETUP/convert.lock")"
MODELS_DIR="$CACHE/models-$MODELS_KEY"
if [[ -f "$MODELS_DIR/manifest.toml" ]]; then
    echo "setup[models]: cached ($MODELS_DIR)"
else
    echo "setup[models]: converting into $MODELS_DIR"
    rm -rf "$CACHE"/models-*.tmp.*  # left by an interrupted run (we hold the lock)
    TMP="$(mktemp -d "$CACHE/models-$MODELS_KEY.tmp.XXXXXX")"
    PHOTO="$(dpkg -L opencv-doc | grep -i '/handSrc.jpg$' | head -n1)"
    LOG="$TMP.log"
    # The converters are chatty (TensorFlow, float16 warnings): keep their output in a log, show
    # our own progress lines, and the log's tail if a phase fails.
    run_phase() {
        local venv="$1"; shift
        if ! "$venv/bin/python" "$SETUP/convert_models.py" "$@" --out "$TMP" >>"$LOG" 2>&1; then
            tail -n 40 "$LOG" >&2
            echo "setup[models]: convert_models.py $1 failed; full log: $LOG" >&2
            return 1
        fi
        grep '^convert_models' "$LOG" | tail -n +$((SHOWN + 1)) || true
        SHOWN="$(grep -c '^convert_models' "$LOG" || true)"
    }
    # The converters' venv (TensorFlow, tf2onnx: 1.7 GB) is only needed here: built when the
    # models are not cached, and removed once they are (RPX_KEEP_CONVERT=1 keeps it), so a fresh
    # CI machine does not carry it through the cargo build.
    step venvs "building the converters' environment"
    CONV_VENV="$(make_venv venv-convert "$SETUP/convert.lock")"
    step models "converting"
    SHOWN=0
    run_phase "$PERC_VENV" collect
    run_phase "$CONV_VENV" convert
    run_phase "$PERC_VENV" manifest --photo "$PHOTO"
    rm -rf "$MODELS_DIR"
    mv -T "$TMP" "$MODELS_DIR"
    mv "$LOG" "$MODELS_DIR/convert.log"
    if [[ "${RPX_KEEP_CONVERT:-0}" != 1 ]]; then
        rm -rf "$CONV_VENV" "$RPX_DIR/venv-convert"
        echo "setup[models]: removed the converters' environment (RPX_KEEP_CONVERT=1 keeps it)"
    fi
fi
ln -sfn "$MODELS_DIR" "$RPX_DIR/models"
echo "setup[models]: $RPX_DIR/models/manifest.toml"

# ---------------------------------------------------------------------------------------------
if [[ -f "$SETUP/sim.sh" ]]; then
    step sim "running setup/sim.sh"
    bash "$SETUP/sim.sh"
fi

# ---------------------------------------------------------------------------------------------
if [[ -f "$SETUP/llm.sh" ]]; then
    step llm "running setup/llm.sh (the KAT imitator's local LLM server; first time: compiles llama.cpp, ~5 min on 2 cores)"
    bash "$SETUP/llm.sh"
fi

STEP=done
echo "setup: done"
