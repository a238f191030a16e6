#!/usr/bin/env bash
# The peer environment of bench/bench_irsim_peer.py: irsim-x 1.1.4 (numpy, its C++ core)
# in .peer/irsim, apart from the project's own environment (irsim-x is a benchmark peer,
# not a dependency). Run once: bash scripts/peer_irsim.sh
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .peer/irsim
.peer/irsim/bin/pip install --quiet "irsim-x==1.1.4"
.peer/irsim/bin/python -c "import cpp, irsim; assert hasattr(cpp, 'BatchSimWorld'); print('irsim-x', irsim.__version__, 'ready in .peer/irsim')"
