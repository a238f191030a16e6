#!/usr/bin/env bash
# Set everything up (idempotent) and run the whole test suite (pure-core and ROS tests).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
bash scripts/setup.sh --test
# shellcheck disable=SC1091
source activate.sh
python -m pytest -q tests "$@"
