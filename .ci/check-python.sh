#!/usr/bin/env bash
# check-python.sh PYTHON REQUIRED: exit 0 if PYTHON is Python REQUIRED (e.g. 3.11), else print one
# line naming what was found and what is needed, and exit 1. Used by `make install` and doctor.sh.
set -uo pipefail
python="${1:-}"
required="$2"
how="install python$required (Debian/Ubuntu: sudo apt-get install python$required python$required-venv) or pass PYTHON=/path/to/python$required"
if [ -z "$python" ] || ! command -v "$python" >/dev/null 2>&1; then
    echo "Python $required is needed; found no python$required or python3 on PATH: $how" >&2
    exit 1
fi
found=$("$python" -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null) || found="unknown"
if [ "$found" != "$required" ]; then
    echo "Python $required is needed; found $python (Python $found): $how" >&2
    exit 1
fi
