#!/usr/bin/env bash
# Regenerates every figure and table of docs/results/ (issue 6): five constraint learners × five seeds
# on Point-Circle and Point-Obstacle, with the budgets this project's 2-core machine allows
# (Point-Circle 10 iterations × 1e5 steps; Point-Obstacle 1e6 + 9 × 2e5 steps). Finished runs are
# reused, so an interrupted invocation continues where it stopped. Extra arguments go to both calls
# (e.g. --jobs 4).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
cargo build --release -p pucl-trainer --bin pucl
PUCL="${PUCL:-target/release/pucl}"
METHODS=pu,pu-no-memory,mecl,bc,bc2
"$PUCL" experiment --env point-circle --methods "$METHODS" --seeds 5 --iterations 10 --out docs/results/point-circle "$@"
"$PUCL" experiment --env point-obstacle --methods "$METHODS" --seeds 5 --iterations 10 --out docs/results/point-obstacle "$@"
