#!/usr/bin/env bash
# Create .venv and install the project into it, with optional extras.
#   bash scripts/setup.sh            # the library alone
#   bash scripts/setup.sh demo       # + matplotlib, for examples/demo.py
#   bash scripts/setup.sh dev        # + the test tools
#   bash scripts/setup.sh rl         # + torch (the CPU build, pinned first) and gymnasium: gbrl
#   bash scripts/setup.sh dev,rl,envs  # + PointMaze (gymnasium-robotics) and MiniGrid, as CI does
set -euo pipefail
cd "$(dirname "$0")/.."
extras="${1:-}"
python3 -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
if [[ ",${extras}," == *",rl,"* ]]; then
    # A plain torch requirement would pull a CUDA build of several GB; take the CPU build first.
    .venv/bin/python -m pip install --quiet "torch==2.13.0"
fi
.venv/bin/python -m pip install --quiet -e ".${extras:+[${extras}]}"
