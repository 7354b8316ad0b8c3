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
ETTRACK_AARCH64=1 .venv/bin/python -m pytest -q tests/aarch64 "$@"
rc=$?
echo "aarch64 check: $(( $(date +%s) - start )) s in all (exit $rc)"
exit "$rc"
