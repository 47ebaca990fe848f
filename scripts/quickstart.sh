#!/usr/bin/env bash
# The README's first command: set everything up from scratch, then run the main job, the paper's
# Table 1 experiment on the MuJoCo plant (results in results/paper_table1/, video in renders/).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/needlebot experiment experiments/paper_table1.toml "$@"
