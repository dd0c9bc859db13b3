#!/usr/bin/env bash
# doctor.sh PYTHON REQUIRED VENV (`make doctor`): what this machine has for `make serve` and
# `make test`, and for each missing piece what needs it and how to install it on Debian/Ubuntu.
# Exits 1 only when something `make serve` needs is missing (Python REQUIRED with venv);
# everything else only makes parts of the test suite skip or run slower.
set -uo pipefail
here="$(dirname "$0")"
# shellcheck source=.ci/system-packages.sh
source "$here/system-packages.sh"
python="${1:-}"
required="$2"
venv="${3:-.venv}"
serve_missing=0
optional_missing=()

ok() { printf '  ok       %s\n' "$1"; }
missing() {  # missing WHAT NEEDED-BY INSTALL
    printf '  MISSING  %s: %s\n           install: %s\n' "$1" "$2" "$3"
}

echo "make doctor: what \`make serve\` and \`make test\` need on this machine"

if message=$(bash "$here/check-python.sh" "$python" "$required" 2>&1); then
    if "$python" -c 'import ensurepip, venv' >/dev/null 2>&1; then
        ok "Python $required: $(command -v "$python")"
    else
        missing "Python $required's venv module" "make serve and make test (make install builds .venv with it)" \
            "sudo apt-get install python$required-venv"
        serve_missing=1
    fi
else
    missing "Python $required" "make serve and make test ($message)" \
        "sudo apt-get install python$required python$required-venv"
    serve_missing=1
fi

if command -v node >/dev/null 2>&1 && command -v npm >/dev/null 2>&1; then
    ok "node $(node --version 2>/dev/null), npm $(npm --version 2>/dev/null)"
else
    missing "node/npm" "the frontend lint (Biome: tests/test_frontend_lint.py, make lint) skips without it" \
        "sudo apt-get install nodejs npm"
    optional_missing+=(node/npm)
fi

for name in "${SYSTEM_PACKAGES[@]}"; do
    if system_package_present "$name"; then
        ok "$name"
    else
        missing "$name" "${SYSTEM_PACKAGE_NEEDED_BY[$name]}" "sudo apt-get install ${SYSTEM_PACKAGE_DEBIAN[$name]}"
        optional_missing+=("$name")
    fi
done

# Which torch make install put into the venv: CPU-only, or CUDA (with its GPU libraries).
if [ -x "$venv/bin/python" ]; then
    torch=$("$venv/bin/python" -c 'import torch; print(torch.__version__, "CUDA " + torch.version.cuda if torch.version.cuda else "CPU")' 2>/dev/null) \
        || torch="not importable (make install installs it)"
    printf '  torch    %s\n' "$torch"
else
    printf '  torch    not installed yet: make install (TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu for the CPU-only build)\n'
fi
printf '  disk     %s free in %s\n' "$(df -Ph . | awk 'NR == 2 {print $4}')" "$(pwd)"

if [ "$serve_missing" -ne 0 ]; then
    echo "make doctor: make serve cannot run: install what is MISSING above for it"
    exit 1
fi
if [ ${#optional_missing[@]} -eq 0 ]; then
    echo "make doctor: everything make serve and make test use is here"
else
    echo "make doctor: make serve can run; missing for parts of make test: ${optional_missing[*]}"
fi
