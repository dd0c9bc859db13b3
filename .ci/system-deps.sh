#!/usr/bin/env bash
# Installs the Debian packages the tests drive for real (.ci/system-packages.sh: postgresql,
# chromium, gcc). Needs root; elsewhere it only says what is missing. It always says what it is
# about to install, and why, before it installs anything.
set -euo pipefail
# shellcheck source=.ci/system-packages.sh
source "$(dirname "$0")/system-packages.sh"
missing=()
for name in "${SYSTEM_PACKAGES[@]}"; do
    system_package_present "$name" || missing+=("$name")
done
if [ ${#missing[@]} -eq 0 ]; then
    exit 0
fi
debian=()
for name in "${missing[@]}"; do
    read -ra packages <<<"${SYSTEM_PACKAGE_DEBIAN[$name]}"
    debian+=("${packages[@]}")
done
if [ "$(id -u)" -ne 0 ]; then
    echo "system-deps: missing ${missing[*]}; install them (sudo apt-get install ${debian[*]}) or those tests skip (make doctor says which)" >&2
    exit 0
fi
echo "system-deps: running as root, so installing with apt-get: ${debian[*]}"
for name in "${missing[@]}"; do
    echo "  ${SYSTEM_PACKAGE_DEBIAN[$name]}: ${SYSTEM_PACKAGE_NEEDED_BY[$name]}"
done
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${debian[@]}" >/dev/null
echo "system-deps: installed ${debian[*]}"
