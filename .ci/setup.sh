#!/usr/bin/env bash
# Idempotent set-up: system libraries (when root), a venv, the package with its test extras.
# CHOLMOD (scikit-sparse) is optional: when it cannot be built, springfem falls back with a warning.
set -uo pipefail
PYTHON=${1:-python3}
VENV=${2:-.venv}

have_pkg() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q "install ok installed"; }

if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    want=()
    for p in libsuitesparse-dev libopenblas0-pthread libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6; do
        have_pkg "$p" || want+=("$p")
    done
    if [ ${#want[@]} -gt 0 ]; then
        echo "setup: installing Debian packages: ${want[*]}"
        apt-get update -qq || echo "setup: apt-get update failed; continuing"
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${want[@]}" \
            || echo "setup: could not install ${want[*]}; continuing without them"
    fi
fi

if [ ! -x "$VENV/bin/python" ]; then
    "$PYTHON" -m venv "$VENV" || { echo "setup: cannot create $VENV"; exit 1; }
fi
PIP=("$VENV/bin/python" -m pip install -q --disable-pip-version-check)
"${PIP[@]}" --upgrade pip setuptools wheel Cython >/dev/null
"${PIP[@]}" -e ".[test]" || { echo "setup: installing springfem failed"; exit 1; }

if [ -f /usr/include/suitesparse/cholmod.h ]; then
    if ! "$VENV/bin/python" -c "import sksparse.cholmod" 2>/dev/null; then
        echo "setup: building scikit-sparse (CHOLMOD) against the system SuiteSparse"
        SUITESPARSE_INCLUDE_DIR=/usr/include/suitesparse \
            "${PIP[@]}" --no-build-isolation "scikit-sparse==0.4.16" \
            || echo "setup: scikit-sparse did not build; springfem will use its fallback solvers"
    fi
else
    echo "setup: SuiteSparse headers not found; springfem will use its fallback solvers"
fi
exit 0
