#!/usr/bin/env bash
# Install what the native FMU tests need and this machine lacks: wine64 (to run the win64
# binaries) and the mingw-w64 cross compiler.  Quiet and idempotent: nothing is done when
# both are there.  Needs root (or sudo) only when something is missing.
set -euo pipefail
missing=()
have_wine() { command -v wine64 >/dev/null 2>&1 || [ -x /usr/lib/wine/wine64 ]; }
have_wine || missing+=(wine64)
command -v x86_64-w64-mingw32-gcc >/dev/null 2>&1 || missing+=(gcc-mingw-w64-x86-64)
[ ${#missing[@]} -eq 0 ] && exit 0
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null 2>&1 || { echo "install_native_tools: need root to install ${missing[*]}" >&2; exit 1; }
    SUDO="sudo"
fi
command -v apt-get >/dev/null 2>&1 || { echo "install_native_tools: no apt-get; install ${missing[*]} by hand" >&2; exit 1; }
echo "install_native_tools: installing ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq >/dev/null
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
