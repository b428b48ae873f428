#!/bin/bash
# One device call of the issue-7 chain (run from the repo root on the GPU machine; carry .whl):
#   bash scripts/gpu_issue7.sh bench               # GPU benchmarks of issues 3, 5, 6 -> $OUT/bench
#   bash scripts/gpu_issue7.sh train RUN VARIANT S # train mia.py:VARIANT in runs/RUN for S seconds
#   bash scripts/gpu_issue7.sh eval RUN NAME [S]   # probes (+ learning curve), publish -> $OUT/NAME
#   bash scripts/gpu_issue7.sh traineval RUN VARIANT S NAME S2  # both, in one call
# Calls of one lease share runs/ (git-ignored, kept between calls), so `train` resumes there.
source scripts/device_setup.sh || exit 1
nvidia-smi --query-gpu=name --format=csv,noheader > "$OUT/gpu.txt"
case "$1" in
  bench)  # most-wanted first: a call cut short by the device budget still brings back the rest
    mkdir -p "$OUT/bench"
    timeout 100 python3 benchmarks/bench_env.py --batch-sizes 4096,16384 --steps 50 --frames 5 \
      --device-agnostic > "$OUT/bench/env.jsonl" 2> "$OUT/bench/env.err"
    timeout 150 python3 benchmarks/bench_train.py --config baseline --steps 10 \
      --profile runs/profile --out "$OUT/bench/train.jsonl" > "$OUT/bench/train.log" 2>&1
    timeout 70 python3 benchmarks/bench_data.py stream --env default --batch 512 --seq-len 10 \
      --calls 3 > "$OUT/bench/stream.jsonl" 2> "$OUT/bench/stream.err"
    timeout 70 python3 benchmarks/soak_physics.py --houses 256 --steps 1000 --chunk 250 \
      --out "$OUT/bench/soak.json" > "$OUT/bench/soak.log" 2>&1
    timeout 110 python3 benchmarks/bench_train.py --config baseline --steps 10 --batch_size 128 \
      --out "$OUT/bench/train.jsonl" >> "$OUT/bench/train.log" 2>&1
    tail -n 3 "$OUT"/bench/*.jsonl "$OUT"/bench/*.log "$OUT/bench/soak.json" ;;
  train)
    run=$2; variant=$3; secs=$4
    timeout $((secs + 150)) python3 -m experiments.train --config "experiments/configs/mia.py:$variant" \
      --workdir "runs/$run" --time_limit "$secs" > "$OUT/train_$run.log" 2>&1
    echo "train rc=$?"; tail -c 1200 "$OUT/train_$run.log"
    mkdir -p "$OUT/$run"; cp "runs/$run"/{metrics.jsonl,config.json} "$OUT/$run/" 2>/dev/null
    ls "runs/$run/ckpt" ;;
  traineval)  # both in one call: RUN VARIANT TRAIN_SECONDS NAME EVAL_SECONDS
    bash "$0" train "$2" "$3" "$4"; bash "$0" eval "$2" "$5" "${6:-540}" ;;
  eval)
    run=$2; name=$3
    timeout "${4:-540}" python3 -m experiments.evaluate --workdir "runs/$run" --curve \
      > "$OUT/eval_$run.log" 2>&1
    echo "eval rc=$?"; tail -c 1500 "$OUT/eval_$run.log"
    python3 -m experiments.publish --workdir "runs/$run" --name "$name" --root "$OUT" \
      --command "bash scripts/gpu_issue7.sh train $run VARIANT SECONDS (one or more calls of one lease), then bash scripts/gpu_issue7.sh eval $run $name" ;;
  *) echo "usage: $0 bench | train RUN VARIANT SECONDS | eval RUN NAME [SECONDS] | traineval ..."
     exit 2 ;;
esac
