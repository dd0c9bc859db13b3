# shellcheck shell=bash
# The system packages the full test suite drives for real, each fact once: how it is found, its
# Debian/Ubuntu package(s) and which feature or test group needs it. Sourced by system-deps.sh
# (`make test`) and doctor.sh (`make doctor`). None of them is needed by `make serve`.
SYSTEM_PACKAGES=(chromium postgresql gcc)
declare -A SYSTEM_PACKAGE_DEBIAN=(
    [chromium]="chromium"
    [postgresql]="postgresql"
    [gcc]="gcc libc6-dev"
)
declare -A SYSTEM_PACKAGE_NEEDED_BY=(
    [chromium]="the browser tests (tests/browser/, marker browser; make screenshots) skip without it"
    [postgresql]="the PostgreSQL tests (marker postgres: tests/api/test_postgres.py, tests/store/, tests/deploy/test_local_deployment.py) skip without its server binaries"
    [gcc]="the compiled MPC solve (worker/empc/codegen.py): without a C compiler runs use the slower uncompiled solvers, and tests/empc/test_compiled_ipopt.py and test_compiled_sqp.py fail"
)

# True when the package's program is installed.
system_package_present() {
    case "$1" in
        chromium) command -v chromium ;;
        postgresql) ls /usr/lib/postgresql/*/bin/initdb ;;  # tests/pg_cluster.py looks there
        gcc) command -v gcc ;;
        *) return 1 ;;
    esac >/dev/null 2>&1
}
