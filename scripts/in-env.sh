#!/usr/bin/env bash
# Run one command in the checkout's environment (bootstrapped venv, workspace, haps-* on PATH), e.g.
#   scripts/in-env.sh haps-plan --out outputs/plan
# The docker image's entry point, so `docker run haps-sar haps-plan ...` works as it does after bootstrap.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/bootstrap.sh
exec "$@"
