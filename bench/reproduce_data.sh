#!/usr/bin/env bash
# The labelled sets of Tables I-III at this machine's scale (the paper-size commands are in the
# README). Resumable: rerun to continue.
#   bash bench/reproduce_data.sh [ROOT]   (default data/r15: the shipped model's sets)
# One conflict per NLP (MAX_CONFLICTS=1), as the shipped model's labels: on data/r3, before verification, 80-83 % of
# the hitting-set tree's second and third conflicts were provably feasible (bench/bench_labels.py --local); since the
# verification of session 9 the same attack refutes 3 of 42 on data/r12, all first conflicts (README, *Verification*).
# Every conflict is verified (SolverConfig.verify_restarts, since c69afe6); an NLP with no conflict that
# survives, or that needs more than MAX_SOLVES solves, is skipped. data/r9 was made with these defaults at
# commit f4b025f (the labelling did not change until 5c1b573; since session 9 a conflict over 8 variables
# must fail 40 verification restarts and a refuted conflict's solution restarts the whole set, so HEAD
# makes slightly different sets, e.g. data/r13 with TRAIN_N=0 TRAIN_MORE_N=0; since session 10 LM's damping
# is adaptive, data/r14; since session 11 there are no strict reductions and z0 holds initial values,
# data/r15, the shipped model's); data/r8 (MAX_SOLVES=0, TRAIN_N=0 TRAIN_MORE_N=0) and data/r5 (before
# verification, at 9fce56b) came before it.
set -euo pipefail
ROOT=${1:-data/r15}
MAX_CONFLICTS=${MAX_CONFLICTS:-1}
FNLP=${FNLP:-.venv/bin/fnlp}
TEST_N=${TEST_N:-148}  # session 12: 148 (the first 48 are the sets of sessions 5-11; a rerun with a larger n extends a set)
TRAIN_N=${TRAIN_N:-160}
TRAIN_MORE_N=${TRAIN_MORE_N:-1040}  # Train NLPs TRAIN_N.. (seeds continue the first set's), read with it by training
TRAIN_MORE2_N=${TRAIN_MORE2_N:-800}  # then seeds TRAIN_N+TRAIN_MORE_N..; only with train_more (session 11: the shipped model reads all three)
TRAIN_MORE3_N=${TRAIN_MORE3_N:-2800}  # then the seeds up to the paper's 4800 Train NLPs (2000..4799); only with train_more2
MAX_SOLVES=${MAX_SOLVES:-100}  # a per-NLP labelling budget (fnlp generate --max-solves); 0: none (data/r8 was made without one)
# EXTEND=10 then extends every folder to up to 10 conflicts per NLP (the paper's labels: a variable is infeasible
# when it lies in any minimal conflict), into $ROOT/NAME_mc10, with `fnlp generate --extend`: the held-out sets
# without a budget, the Train folders with EXTEND_SOLVES new solves per NLP (session 19: 75, after which the
# held-out Train set found no more conflicts, only proved there were none).
EXTEND=${EXTEND:-0}
EXTEND_SOLVES=${EXTEND_SOLVES:-75}
gen() { nice -n 5 "$FNLP" generate --max-conflicts "$MAX_CONFLICTS" --max-solves "$MAX_SOLVES" --workers 2 --no-progress --json "$@"; }
gen --setting train   --n "$TEST_N"  --seed 4000000 --out "$ROOT/train_test" --shard-size 4
gen --setting blocks  --n "$TEST_N"  --seed 1000000 --out "$ROOT/blocks_test"  --shard-size 4
gen --setting robots  --n "$TEST_N"  --seed 2000000 --out "$ROOT/robots_test"  --shard-size 4
gen --setting actions --n "$TEST_N"  --seed 3000000 --out "$ROOT/actions_test" --shard-size 4
if [ "$TRAIN_N" -gt 0 ]; then
  gen --setting train --n "$TRAIN_N" --seed 0 --out "$ROOT/train" --shard-size 10
fi
seed=$TRAIN_N  # each later Train folder continues the seeds of the ones before it, and only after a non-empty one
for part in "train_more:$TRAIN_MORE_N" "train_more2:$TRAIN_MORE2_N" "train_more3:$TRAIN_MORE3_N"; do
  n=${part#*:}
  [ "$n" -gt 0 ] || break
  gen --setting train --n "$n" --seed "$seed" --out "$ROOT/${part%%:*}" --shard-size 20
  seed=$((seed + n))
done
if [ "$EXTEND" -gt 1 ]; then
  ext() { nice -n 5 "$FNLP" generate --extend "$ROOT/$1" --max-conflicts "$EXTEND" --out "$ROOT/${1}_mc$EXTEND" \
      --workers 2 --no-progress --json "${@:2}"; }
  for s in train_test blocks_test robots_test actions_test; do ext "$s"; done
  for s in train train_more train_more2 train_more3; do
    if [ -d "$ROOT/$s" ]; then ext "$s" --max-solves "$EXTEND_SOLVES"; fi
  done
fi
