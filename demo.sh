#!/usr/bin/env bash
# Set everything up (idempotent) and run the main job: simulator + Braitenberg
# controller + bag recorder for 20 s of simulated time; writes out/demo/.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
bash scripts/setup.sh
# shellcheck disable=SC1091
source activate.sh
python scripts/main_job.py --out out/demo "$@"
