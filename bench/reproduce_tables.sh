#!/usr/bin/env bash
# Tables I-III from the sets of bench/reproduce_data.sh: train the GNN and both baselines on
# Train (same data, same budget, seed 0), evaluate them on the four held-out sets, run Table III.
#   bash bench/reproduce_tables.sh [DATA_ROOT] [OUT]   (defaults data/sets, out/tables)
# Env: TRAIN_LABELS (one: one conflict per plan, the default; mc10: the folders reproduce_data.sh EXTEND=10 made),
#      ROUNDS (GNN K, default 8), GNN_CONFIG (more KEY=VALUE for the GNN, e.g. "dropout=0.1"), THREADS (torch's, 0 = default), BATCH (graphs per step, default 8), BENCH_LIMIT (infeasible NLPs per set in Table III, 0 = all),
#      METHODS, PARTIAL=1 to use the finished shards of a Train set still being generated,
#      GNN_SEEDS (default "0": one GNN; "0 1 2": one per seed, JOBS at a time, and gnn.pt their `fnlp ensemble`).
#      DEEP_SEEDS (default none) and DEEP_ROUNDS (default 12): ensemble members more, trained with K = DEEP_ROUNDS and
#      early stopping after 20 epochs (e.g. GNN_SEEDS="0 1 2 3" DEEP_SEEDS=0).
set -euo pipefail
DATA=${1:-data/sets}
OUT=${2:-out/tables}
FNLP=${FNLP:-.venv/bin/fnlp}
ROUNDS=${ROUNDS:-8}
BATCH=${BATCH:-8}
GNN_CONFIG=${GNN_CONFIG:-}
THREADS=${THREADS:-0}
BENCH_LIMIT=${BENCH_LIMIT:-0}
METHODS=${METHODS:-quickxplain,expert,gnn-g1,gnn-e,gnn,gnn[reduce=quickxplain],gnn-g1[reduce=quickxplain,narrow=true],oracle}
PART=${PARTIAL:+--partial}
GNN_SEEDS=${GNN_SEEDS:-0}
DEEP_SEEDS=${DEEP_SEEDS:-}
DEEP_ROUNDS=${DEEP_ROUNDS:-12}
JOBS=${JOBS:-2}  # trainings, and below sets benchmarked, side by side (one per core)
mkdir -p "$OUT"
TRAIN_LABELS=${TRAIN_LABELS:-one}  # "one": the Train folders' first conflicts; "mc10": their every-conflict copies (EXTEND=10)
if [ "$TRAIN_LABELS" = mc10 ]; then  # every Train folder of reproduce_data.sh, in one labelling only
  TRAIN_DIRS=$(ls -d "$DATA"/train_mc10 "$DATA"/train_more*_mc10 2>/dev/null || true)
else
  TRAIN_DIRS=$(ls -d "$DATA"/train "$DATA"/train_more* 2>/dev/null | grep -v '_mc[0-9]*$' || true)
fi
train() {  # train ARCH SEED OUT_MODEL [ARGS...]: skipped when OUT_MODEL exists; an interrupted one resumes
  local arch=$1 seed=$2 model=$3; shift 3
  [ -f "$model" ] || { "$FNLP" train --data $TRAIN_DIRS $PART --out "$model" --arch "$arch" \
      --epochs 300 --patience 30 --seed "$seed" --batch-size "$BATCH" --threads "$THREADS" "$@" --json > "$model.json.tmp" \
      && mv "$model.json.tmp" "$(dirname "$model")/train_$(basename "$model" .pt).json"; }
}
gnn_cfg=(--config "rounds=$ROUNDS"); for kv in $GNN_CONFIG; do gnn_cfg+=(--config "$kv"); done
deep_cfg=(--config "rounds=$DEEP_ROUNDS"); for kv in $GNN_CONFIG; do deep_cfg+=(--config "$kv"); done
if [ "$GNN_SEEDS" = 0 ] && [ -z "$DEEP_SEEDS" ]; then
  train gnn 0 "$OUT/gnn.pt" "${gnn_cfg[@]}"
else  # one member per seed, side by side (JOBS at a time), then their ensemble
  # Members validate with the same K on every graph; the ensemble then scales K with the diameter against the
  # Train graphs' median (docs/design.md, *K grows with the graph*).
  members=()
  for seed in $GNN_SEEDS; do
    train gnn "$seed" "$OUT/gnn_s$seed.pt" "${gnn_cfg[@]}" --config reference_diameter=0 &
    members+=(--model "$OUT/gnn_s$seed.pt")
    while [ "$(jobs -rp | wc -l)" -ge "$JOBS" ]; do wait -n; done
  done
  for seed in $DEEP_SEEDS; do
    deep="$OUT/gnn_k${DEEP_ROUNDS}_s$seed.pt"
    train gnn "$seed" "$deep" "${deep_cfg[@]}" --config reference_diameter=0 --patience 20 &
    members+=(--model "$deep")
    while [ "$(jobs -rp | wc -l)" -ge "$JOBS" ]; do wait -n; done
  done
  wait
  [ -f "$OUT/gnn.pt" ] || "$FNLP" ensemble "${members[@]}" --reference-data $TRAIN_DIRS --out "$OUT/gnn.pt"
fi
for arch in mlp mlp_seq; do train "$arch" 0 "$OUT/$arch.pt"; done
for s in train blocks robots actions; do
  "$FNLP" evaluate --data "$DATA/${s}_test" --model "$OUT/gnn.pt" --model "$OUT/mlp.pt" --model "$OUT/mlp_seq.pt" \
      --json > "$OUT/eval_$s.json.tmp" && mv "$OUT/eval_$s.json.tmp" "$OUT/eval_$s.json"
  every="$DATA/${s}_test_mc10"  # the same plans labelled with every conflict (reproduce_data.sh EXTEND=10), if made
  if [ -d "$every" ]; then
    "$FNLP" evaluate --data "$every" --model "$OUT/gnn.pt" --model "$OUT/mlp.pt" --model "$OUT/mlp_seq.pt" \
        --json > "$OUT/evalmc_$s.json.tmp" && mv "$OUT/evalmc_$s.json.tmp" "$OUT/evalmc_$s.json"
  fi
done
bench() {  # Table III on one held-out set; every method on each NLP in this one process
  [ -f "$OUT/bench_$1.json" ] || { "$FNLP" bench --data "$DATA/${1}_test" --model "$OUT/gnn.pt" --methods "$METHODS" --threads "$THREADS" \
      --limit "$BENCH_LIMIT" --png "$OUT/bench_$1.png" --rows "$OUT/bench_$1_rows.json" --json > "$OUT/bench_$1.json.tmp" 2> "$OUT/bench_$1.log" \
      && mv "$OUT/bench_$1.json.tmp" "$OUT/bench_$1.json"; }
}
for s in train blocks robots actions; do
  bench "$s" &
  while [ "$(jobs -rp | wc -l)" -ge "$JOBS" ]; do wait -n; done
done
wait
"${PYTHON:-.venv/bin/python}" bench/tables.py "$OUT" | tee "$OUT/tables.md"
