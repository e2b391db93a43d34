#!/bin/sh
# cs1 with AUTO-07p and vdbvp side by side (docs/performance.md).
#
#   benchmarks/auto_cs1/run.sh [AUTO_DIR [options of python -m vdbvp.bench]]
#
# AUTO_DIR (default: $HOME/auto-07p) is where AUTO-07p is, or goes: if it has no
# build yet, its public source is cloned there at a fixed commit, configured without
# plotting, GUI, OpenMP and MPI, and built with gfortran. Nothing of AUTO enters
# this repository. Then `python -m vdbvp.bench --auto AUTO_DIR` runs both tools and
# writes docs/performance.md and docs/bench-results.json. PYTHON names the
# interpreter (default python3); it needs vdbvp's dependencies.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
dest=${1:-$HOME/auto-07p}
[ $# -gt 0 ] && shift
commit=44cc1c42a888179bdbd608a40613caee9cbc4675     # AUTO-07p master of 2025-06-26

if ! ls "$dest"/lib/*.o >/dev/null 2>&1; then
    if [ ! -d "$dest/src" ]; then
        git clone https://github.com/auto-07p/auto-07p.git "$dest"
        git -C "$dest" checkout -q "$commit"
    fi
    (cd "$dest" &&
     ./configure --enable-plaut=no --enable-plaut04=no --enable-gui=no \
                 --without-openmp --without-mpi --with-optimization-flags=-O2 &&
     make)
fi
cd "$root"
PYTHONPATH="$root${PYTHONPATH:+:$PYTHONPATH}" exec "${PYTHON:-python3}" -m vdbvp.bench \
    --auto "$dest" "$@"
