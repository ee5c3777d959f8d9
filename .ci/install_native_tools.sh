#!/usr/bin/env bash
# Install what the native FMU tests need and this machine lacks: wine64 (to run the win64
# binaries), the mingw-w64 cross compiler, and the locales de_DE.UTF-8 and fr_FR.UTF-8 (the
# decimal-comma hosts of tests/faults/test_locale.py; generated with localedef from the
# `locales` package, about 5 s, rather than the 200 MB of `locales-all`).  Quiet and
# idempotent: nothing is done when all are there.  Needs root (or sudo) only when something
# is missing.
set -euo pipefail
missing=()
have_wine() { command -v wine64 >/dev/null 2>&1 || [ -x /usr/lib/wine/wine64 ]; }
have_wine || missing+=(wine64)
command -v x86_64-w64-mingw32-gcc >/dev/null 2>&1 || missing+=(gcc-mingw-w64-x86-64)
command -v localedef >/dev/null 2>&1 || missing+=(locales)
LOCALES="de_DE fr_FR"
have_locale() { locale -a 2>/dev/null | grep -qix "$1.utf-\?8"; }
need_locales=()
for l in $LOCALES; do have_locale "$l" || need_locales+=("$l"); done
[ ${#missing[@]} -eq 0 ] && [ ${#need_locales[@]} -eq 0 ] && exit 0
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null 2>&1 || { echo "install_native_tools: need root to install ${missing[*]} ${need_locales[*]}" >&2; exit 1; }
    SUDO="sudo"
fi
if [ ${#missing[@]} -gt 0 ]; then
    command -v apt-get >/dev/null 2>&1 || { echo "install_native_tools: no apt-get; install ${missing[*]} by hand" >&2; exit 1; }
    echo "install_native_tools: installing ${missing[*]}" >&2
    export DEBIAN_FRONTEND=noninteractive
    $SUDO apt-get update -qq >/dev/null
    $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
for l in "${need_locales[@]}"; do
    echo "install_native_tools: generating the locale $l.UTF-8" >&2
    $SUDO localedef -i "$l" -f UTF-8 "$l.UTF-8"
done
