#!/usr/bin/env bash
# Run the whole test suite (bootstraps the checkout first). Extra arguments go to pytest (after ours, so
# `-n 0` runs it in one process). Two pytest-xdist workers, one test module each at a time (a module's
# fixtures, e.g. a graph run, stay in one worker), the longest modules first (tests/conftest.py).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/bootstrap.sh
exec python -m pytest -n 2 --dist loadfile --no-loadscope-reorder "$@"
