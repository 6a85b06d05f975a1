#!/usr/bin/env bash
# Fly the whole default mission (bootstraps the checkout first). Extra arguments go to haps-mission.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/bootstrap.sh
exec python -m haps_bringup.mission "$@"
