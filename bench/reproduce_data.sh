#!/usr/bin/env bash
# The labelled sets of Tables I-III at this machine's scale (the paper-size commands are in
# docs/results.md). Resumable: rerun to continue.
#   bash bench/reproduce_data.sh [ROOT]   (default data/sets)
# One conflict per NLP (MAX_CONFLICTS=1) by default; EXTEND=10 adds the others (below). Every conflict is
# verified (SolverConfig.verify_restarts, docs/design.md); an NLP with no conflict that survives, or that needs
# more than MAX_SOLVES solves, is skipped and named in its folder's manifest.
set -euo pipefail
ROOT=${1:-data/sets}
MAX_CONFLICTS=${MAX_CONFLICTS:-1}
FNLP=${FNLP:-.venv/bin/fnlp}
TEST_N=${TEST_N:-148}  # NLPs per held-out set (a rerun with a larger n extends a set)
TRAIN_N=${TRAIN_N:-160}
TRAIN_MORE_N=${TRAIN_MORE_N:-1040}  # Train NLPs TRAIN_N.. (seeds continue the first set's), read with it by training
TRAIN_MORE2_N=${TRAIN_MORE2_N:-800}  # then seeds TRAIN_N+TRAIN_MORE_N..; only with train_more
TRAIN_MORE3_N=${TRAIN_MORE3_N:-2800}  # then the seeds up to the paper's 4800 Train NLPs (2000..4799); only with train_more2
MAX_SOLVES=${MAX_SOLVES:-300}  # a per-NLP labelling budget (fnlp generate --max-solves), past the most a plan needs on fresh sets (175; docs/verification.md); 0: none
# EXTEND=10 then extends every folder to up to 10 conflicts per NLP (the paper's labels: a variable is infeasible
# when it lies in any minimal conflict), into $ROOT/NAME_mc10, with `fnlp generate --extend`: the held-out sets
# without a budget, the Train folders with EXTEND_SOLVES new solves per NLP (75: past it the held-out Train set
# finds no more conflicts, only proves there are none).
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
