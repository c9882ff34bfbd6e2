#!/usr/bin/env bash
# Install everything neubtf_mi needs on a Debian/Ubuntu machine (idempotent).
#   - libLLVM >= 17 for Dr.Jit's LLVM backend (Debian 12's default libLLVM 15
#     aborts on dr.maximum/dr.minimum): the Debian package libllvm19;
#   - the package itself (editable) with its Python dependencies, pytest and
#     Ray (the `cluster` extra: the job runner's Ray back end, which the tests run).
# With --tests, also what the viewer's browser tests need: Debian's chromium
# package and Playwright (the `browser` extra), which drives it; no browser is
# ever downloaded by Playwright. Without it, no browser is installed.
set -euo pipefail
cd "$(dirname "$0")/.."

TESTS=0
for arg in "$@"; do
    case "$arg" in
        --tests) TESTS=1 ;;
        *) echo "install.sh: unknown option $arg (usage: install.sh [--tests])" >&2; exit 2 ;;
    esac
done

SUDO=""
[ "$(id -u)" -ne 0 ] && SUDO="sudo"
APT_UPDATED=0
apt_install() {
    if [ "$APT_UPDATED" -eq 0 ]; then
        $SUDO apt-get update -qq
        APT_UPDATED=1
    fi
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "$@" >/dev/null
}

have_llvm() {
    python3 - <<'PY' 2>/dev/null
import importlib.util, sys
spec = importlib.util.spec_from_file_location("_llvm", "neubtf_mi/_llvm.py")
m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m)
m.find_libllvm()
PY
}

if ! have_llvm; then
    echo "installing libllvm19 (Dr.Jit's LLVM backend needs libLLVM >= 17) ..."
    apt_install libllvm19
fi

EXTRAS="test,cluster"
if [ "$TESTS" -eq 1 ]; then
    if ! command -v chromium >/dev/null 2>&1; then
        echo "installing chromium (the viewer's browser tests) ..."
        apt_install chromium
    fi
    EXTRAS="test,cluster,browser"
fi
python3 -m pip install -q --disable-pip-version-check -e ".[$EXTRAS]"
