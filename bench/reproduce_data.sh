#!/usr/bin/env bash
# The labelled sets behind the shipped model and Tables I-III, at this session's scale
# (the paper-size commands are in the README). Resumable: rerun to continue.
#   bash bench/reproduce_data.sh [ROOT]   (default data/r5)
# One conflict per NLP (MAX_CONFLICTS=1): under this oracle 80-83 % of the hitting-set tree's second
# and third conflicts were provably feasible, the first ones 31-40 % (bench/bench_labels.py --local on data/r3).
set -euo pipefail
ROOT=${1:-data/r5}
MAX_CONFLICTS=${MAX_CONFLICTS:-1}
FNLP=${FNLP:-.venv/bin/fnlp}
TEST_N=${TEST_N:-48}
TRAIN_N=${TRAIN_N:-160}
TRAIN_MORE_N=${TRAIN_MORE_N:-620}  # Train NLPs TRAIN_N.. (seeds continue the first set's), read with it by training
gen() { nice -n 5 "$FNLP" generate --max-conflicts "$MAX_CONFLICTS" --workers 2 --no-progress --json "$@"; }
gen --setting train   --n "$TEST_N"  --seed 4000000 --out "$ROOT/train_test" --shard-size 4
gen --setting blocks  --n "$TEST_N"  --seed 1000000 --out "$ROOT/blocks_test"  --shard-size 4
gen --setting robots  --n "$TEST_N"  --seed 2000000 --out "$ROOT/robots_test"  --shard-size 4
gen --setting actions --n "$TEST_N"  --seed 3000000 --out "$ROOT/actions_test" --shard-size 4
gen --setting train   --n "$TRAIN_N" --seed 0       --out "$ROOT/train"        --shard-size 10
if [ "$TRAIN_MORE_N" -gt 0 ]; then
  gen --setting train --n "$TRAIN_MORE_N" --seed "$TRAIN_N" --out "$ROOT/train_more" --shard-size 20
fi
