#!/usr/bin/env bash
# Run the whole test suite (bootstraps the checkout first). Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/bootstrap.sh
exec python -m pytest "$@"
