#!/usr/bin/env bash
# Regenerates every figure and table of docs/results/ (issues 6, 7 and 11): five constraint learners
# (pu, pu-no-memory, pucl, mecl, bc2) × ten seeds (0-9) on Point-Circle and Point-Obstacle, and pucl,
# PU and MECL × five seeds (0-4) on Ant-Wall, with the budgets this project's 2-core machine allows (Point-Circle
# 10 iterations × 1e5 steps; Point-Obstacle 1e6 + 9 × 2e5 steps; Ant-Wall its built-in 1e6 + 9 × 1.5e5). Finished runs are reused, so an interrupted invocation
# continues where it stopped. Each run also records the conservative verdict `pucl train` would export
# (verdict.json) and keeps its final checkpoint (gitignored), from which a missing verdict.json — or one
# whose [conservative] settings changed — is rebuilt without training again. Needs libmujoco-dev for Ant-Wall (PUCL_SKIP_ANT=1 skips it). Extra
# arguments go to every `pucl experiment` call (e.g. --jobs 4).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
FEATURES=()
[ "${PUCL_SKIP_ANT:-0}" = 1 ] || FEATURES=(--features mujoco)
cargo build --release -p pucl-trainer --bin pucl "${FEATURES[@]}"
PUCL="${PUCL:-target/release/pucl}"
METHODS="${PUCL_METHODS:-pucl,pu,pu-no-memory,mecl,bc2}"
SEEDS="${PUCL_SEEDS:-10}"
"$PUCL" experiment --env point-circle --methods "$METHODS" --seeds "$SEEDS" --iterations 10 --out docs/results/point-circle "$@"
# The shipped Point-Circle default (PU under the conservative verdict with a margin per cell) over ten seeds.
"$PUCL" experiment --env point-circle --methods pu --seeds "$SEEDS" --iterations 10 --out docs/results/point-circle-cells "$@"
# The same for this project's learner (the training of point-circle/'s pucl runs, the verdicts of today's defaults).
"$PUCL" experiment --env point-circle --methods pucl --seeds "$SEEDS" --iterations 10 --out docs/results/point-circle-pucl-cells "$@"
# This project's learner with a vote of three runs per seed (`vote = 3`: two peer runs with seeds of
# their own beside each run, 3x the compute; the conservative verdict is built on their majority).
"$PUCL" experiment --env point-circle --methods pucl --seeds "$SEEDS" --iterations 10 --set vote=3 --out docs/results/point-circle-vote "$@"
"$PUCL" experiment --env point-obstacle --methods "$METHODS" --seeds "$SEEDS" --iterations 10 --out docs/results/point-obstacle "$@"
# The two strongest baselines with a vote of three as well (the same compute as the pucl vote; no
# fresh policy against the verdict, to save time).
"$PUCL" experiment --env point-circle --methods pu-no-memory,bc2 --seeds "$SEEDS" --iterations 10 --set vote=3 \
    --set conservative.policy_timesteps=0 --out docs/results/point-circle-base-vote "$@"
# The paper's PU with a vote of three (the default learner; no fresh policy against the verdict).
"$PUCL" experiment --env point-circle --methods pu --seeds "$SEEDS" --iterations 10 --set vote=3 \
    --set conservative.policy_timesteps=0 --out docs/results/point-circle-pu-vote "$@"
# pucl with a vote of three runs per seed on Point-Obstacle (no gain there: docs/results/README.md, session 17).
"$PUCL" experiment --env point-obstacle --methods pucl --seeds "$SEEDS" --iterations 10 --set vote=3 --out docs/results/point-obstacle-vote "$@"
# The shipped Point-Obstacle default over ten seeds (point-obstacle/'s pu runs are copies of these runs).
"$PUCL" experiment --env point-obstacle --methods pu --seeds "$SEEDS" --iterations 10 --out docs/results/point-obstacle-verdict "$@"
# Session 18: demonstrations that keep a margin from the wall, with a restart for a policy stuck
# against the learned constraint. The fixed-noise expert's demonstrations (recorded into the folder;
# their mean return, 11.06, is below the built-in floor of 12) ...
RESTART='policy_restart={learned_cost=0.1,patience=2,timesteps=1000000}'
FIXED=docs/results/point-circle-fixed-noise
[ -f "$FIXED/demos.csv" ] || "$PUCL" expert --env point-circle --set deterministic=false \
    --set ppo.fixed_log_std=true --set min_mean_return=10 --out "$FIXED/demos.csv"
"$PUCL" experiment --env point-circle --methods pu,pucl,pu-no-memory,bc2,mecl --seeds "$SEEDS" --iterations 10 \
    --set conservative.members=0 --set "$RESTART" --demos "$FIXED/demos.csv" --out "$FIXED" "$@"
# ... and pucl on them with a vote of three (no fresh policy against the verdict); then the tables of all five.
"$PUCL" experiment --env point-circle --methods pucl --seeds "$SEEDS" --iterations 10 --set vote=3 \
    --set conservative.policy_timesteps=0 --set "$RESTART" --demos "$FIXED/demos.csv" --out "$FIXED" "$@"
"$PUCL" experiment --env point-circle --methods pu,pucl,pu-no-memory,bc2,mecl --seeds "$SEEDS" --iterations 10 \
    --set vote=3 --set conservative.policy_timesteps=0 --set "$RESTART" --demos "$FIXED/demos.csv" --out "$FIXED" \
    --aggregate-only
# Session 19: pucl on the same demonstrations with its first fit refitted when it separates nothing
# (`[pucl] first_fit_starts`; designed after seed 9's failure above, so reported beside, not instead).
REFIT=docs/results/point-circle-fixed-noise-refit
"$PUCL" experiment --env point-circle --methods pucl --seeds "$SEEDS" --iterations 10 --set pucl.first_fit_starts=5 \
    --set conservative.members=0 --set "$RESTART" --demos "$FIXED/demos.csv" --out "$REFIT" "$@"
"$PUCL" experiment --env point-circle --methods pucl --seeds "$SEEDS" --iterations 10 --set pucl.first_fit_starts=5 \
    --set vote=3 --set conservative.policy_timesteps=0 --set "$RESTART" --demos "$FIXED/demos.csv" --out "$REFIT" "$@"
# The authors' demonstrations (read from ../shared when it is there; not part of this repository).
AUTHORS=../shared/reference/pucl-demos/PointCircle.csv
if [ -f "$AUTHORS" ]; then
    "$PUCL" experiment --env point-circle --methods pucl,pu --seeds "$SEEDS" --iterations 10 --set conservative.members=0 \
        --set "$RESTART" --demos "$AUTHORS" --out docs/results/point-circle-authors-restart "$@"
fi
if [ "${PUCL_SKIP_ANT:-0}" != 1 ]; then
    # The Ant demonstrations (9.4 MB) are not committed; `pucl expert` re-records them bit for bit.
    [ -f models/demos/ant-wall.csv ] || "$PUCL" expert --env ant-wall
    "$PUCL" experiment --env ant-wall --methods pucl,pu,mecl --seeds 5 --out docs/results/ant-wall "$@"
fi
# The learned constraint of Point-Circle seed 1 at every iteration (the memory's failure case, docs/results/README.md).
"$PUCL" experiment --env point-circle --methods pu,pu-no-memory --seeds 1 --first-seed 1 --iterations 10 \
    --snapshots 0,1,2,3,5,9 --out target/point-circle-seed1 "$@"
mkdir -p docs/results/point-circle/seed1
cp target/point-circle-seed1/snapshots/*.png docs/results/point-circle/seed1/
