#!/usr/bin/env bash
# Set up vtcsuite on this machine: a virtual environment at .venv/ with the project
# installed (editable) and, where the system has no LLVM that Dr.Jit's llvm_ad_rgb
# variant can use, Debian's libllvm19. Idempotent: a second run checks a stamp and
# returns in well under a second when nothing changed.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
venv="$root/.venv"
py="${PYTHON:-python3}"

log() { printf '[setup] %s\n' "$*" >&2; }

# --- 1. An LLVM that Dr.Jit 1.5 can JIT with (LLVM 14/15 abort the process). -----------
have_good_llvm() {
    if [ -n "${DRJIT_LIBLLVM_PATH:-}" ] && [ -e "${DRJIT_LIBLLVM_PATH}" ]; then return 0; fi
    local f
    for f in /usr/lib/x86_64-linux-gnu/libLLVM.so.* /usr/lib/x86_64-linux-gnu/libLLVM-1[6-9]*.so* \
             /usr/lib/x86_64-linux-gnu/libLLVM-2[0-9]*.so* /usr/lib/aarch64-linux-gnu/libLLVM.so.* \
             /usr/lib/aarch64-linux-gnu/libLLVM-1[6-9]*.so* /usr/lib/llvm-1[6-9]/lib/libLLVM*.so* \
             /usr/lib/llvm-2[0-9]/lib/libLLVM*.so*; do
        [ -e "$f" ] && return 0
    done
    return 1
}
if ! have_good_llvm; then
    if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
        log "no LLVM >= 16 found; installing Debian's libllvm19 for Mitsuba's llvm_ad_rgb variant"
        export DEBIAN_FRONTEND=noninteractive
        apt-get install -y -q libllvm19 >/dev/null 2>&1 || {
            apt-get update -q >/dev/null && apt-get install -y -q libllvm19 >/dev/null; } ||
            log "WARNING: could not install libllvm19; rendering falls back to scalar_rgb (about 4x slower)"
    else
        log "WARNING: no LLVM >= 16 and no root/apt-get: rendering falls back to scalar_rgb"
    fi
fi

# --- 2. The virtual environment and the project. -------------------------------------------
if [ ! -x "$venv/bin/python" ]; then
    log "creating $venv"
    "$py" -m venv "$venv"
fi
stamp="$venv/.vtcsuite-installed"
want="$(cat pyproject.toml | sha256sum | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ] || ! "$venv/bin/python" -c "import vtcsuite" 2>/dev/null; then
    log "installing vtcsuite and its dependencies into $venv"
    "$venv/bin/python" -m pip install -q --disable-pip-version-check --upgrade pip "setuptools>=77" wheel 2>&1 | grep -v '^WARNING: Location' >&2 || true
    "$venv/bin/python" -m pip install -q --disable-pip-version-check -e ".[test]" 2>&1 | grep -v '^WARNING: Location' >&2 || true
    "$venv/bin/python" -c "import vtcsuite, vtcsuite.analysis, mitsuba, drjit, OpenEXR, numba" ||
        { log "ERROR: the installation is incomplete (see pip output above)"; exit 1; }
    echo "$want" > "$stamp"
fi
