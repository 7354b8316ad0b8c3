#!/usr/bin/env bash
# The aarch64 check in one command: the emulator (qemu.sh), the emulated Python (python_env.sh, cached), then
# the tests (tests/aarch64, ETTRACK_AARCH64=1), and the whole run's wall time. Extra arguments go to pytest.
set -u -o pipefail
REPO=$(cd "$(dirname "$0")/../.." && pwd)
cd "$REPO" || exit 1
start=$(date +%s)
bash scripts/aarch64/qemu.sh >/dev/null || exit 1
bash scripts/aarch64/python_env.sh >/dev/null || exit 1
echo "aarch64 check: emulator and emulated Python ready after $(( $(date +%s) - start )) s"
# two workers, a file each: the emulated Python job (test_aarch64.py) and the C++ tool's runs (test_cpp_aarch64.py) are
# single-threaded, so they take the two cores side by side; the exports are made once for both (tests/once.py)
ETTRACK_AARCH64=1 .venv/bin/python -m pytest -q -n 2 --dist loadfile tests/aarch64 "$@"
rc=$?
echo "aarch64 check: $(( $(date +%s) - start )) s in all (exit $rc)"
exit "$rc"
