#!/usr/bin/env bash
# Set everything up (idempotent) and run the main job: thesis chapter 3, a simulated
# robot with a disturbed wheel through controller -> predictor -> correction, and without
# correction, 20 s of simulated time each, recorded to bags; writes out/demo/.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
bash scripts/setup.sh
# shellcheck disable=SC1091
source activate.sh
python scripts/main_job.py --out out/demo "$@"
