#!/usr/bin/env bash
# Set everything up (idempotent) and run the whole test suite (pure-core and ROS tests).
# Extra arguments go to pytest (e.g. `bash test.sh -n 0` runs it in one process).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
bash scripts/setup.sh --test
# shellcheck disable=SC1091
source activate.sh
# Two worker processes (pytest-xdist): one test's DDS and subprocess waits overlap another's
# work. Each worker has its own DDS domain; the files that start Ray share one worker.
python -m pytest -q -n 2 --dist loadgroup tests "$@"
