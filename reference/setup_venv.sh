#!/usr/bin/env bash
# Create (once) the Python environment for the Mitsuba cross-check at target/venv-mitsuba and
# print its python path on the last line. Idempotent: a venv whose requirements stamp matches
# requirements.txt is reused as is.
#
# llvm_ad_rgb needs an LLVM shared library; Debian 12's libllvm15 miscompiles (x86 `fminimum`
# selection error), so as root we install libllvm19 when it is missing. Without it the scripts
# fall back to scalar_rgb (see reference/common.py: pick_variant).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/.." && pwd)"
venv="${TILTLENS_MITSUBA_VENV:-$root/target/venv-mitsuba}"
req="$here/requirements.txt"
stamp="$venv/.requirements.sha256"
want="$(sha256sum "$req" | cut -d' ' -f1)"

if [ ! -x "$venv/bin/python" ] || [ "$(cat "$stamp" 2>/dev/null || true)" != "$want" ]; then
    echo "setup_venv: creating $venv" >&2
    python3 -m venv "$venv"
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req" >&2
    echo "$want" > "$stamp"
fi

# LLVM for Dr.Jit's CPU backend.
if ! ls /usr/lib/x86_64-linux-gnu/libLLVM.so.19* >/dev/null 2>&1 && \
   ! ls /usr/lib/*/libLLVM-19.so* >/dev/null 2>&1; then
    if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
        echo "setup_venv: installing libllvm19 for llvm_ad_rgb" >&2
        (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libllvm19) >&2 \
            || echo "setup_venv: libllvm19 not installed; Mitsuba will use scalar_rgb" >&2
    else
        echo "setup_venv: libllvm19 missing and not root; Mitsuba will use scalar_rgb" >&2
    fi
fi
echo "$venv/bin/python"
