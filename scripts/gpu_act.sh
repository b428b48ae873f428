#!/bin/bash
# Issue 15 on one GPU lease (run from the repo root on the device, carry .whl): train the cpu-size
# agent (mia.py:cpu) on the on-device expert stream, then score it with sampled and greedy decoding.
#   bash scripts/gpu_act.sh train RUN SECONDS [--config.x=v ...]  # first call creates, later resume
#   bash scripts/gpu_act.sh eval RUN [SECONDS]                    # -> $OUT/RUN/{sample,greedy}
#   bash scripts/gpu_act.sh oneshot RUN TRAIN_S TOTAL_S  # one call: train, bring the checkpoint
#        back ($OUT/RUN/ckpt_*.tgz, to evaluate on CPU), then greedy and sampled probes, no baselines
# Calls of one lease share runs/ (git-ignored, kept while the machine is warm).
source scripts/device_setup.sh || exit 1
# The stream's windows follow each other per row, so the memory state carries over (as it does in
# closed-loop play); batch 128 x 16 macro steps; checkpoints every 1,000 steps for the curve. The
# setter keeps instructing until the episode ends (no idle tail) and move/look bins are smoothed.
ACT_FLAGS="--config.data.source=stream --config.train.batch_size=128 --config.train.unroll=16
  --config.train.carry_state=True --config.train.warmup=500 --config.train.log_every=100
  --config.train.ckpt_every=1000 --config.train.val_every=1000 --config.train.keep=20
  --config.train.steps=30000 --config.eval.videos=1 --config.env.instr_per_episode=40
  --config.loss.bin_sigma=1.5"
t0=$(date +%s); phase() { echo "[$(( $(date +%s) - t0 )) s] $*"; }
# logtail FILE LINES: whole last lines (a byte-count tail can cut a progress bar's character).
logtail() { tr '\r' '\n' < "$1" | grep -v '^[[:space:]]*$' | tail -n "$2"; }
case "$1" in
  train)
    run=$2; secs=$3; shift 3
    cfg=""; [ -f "runs/$run/config.json" ] || cfg="--config experiments/configs/mia.py:cpu $ACT_FLAGS $*"
    phase "train $run for $secs s"
    timeout $((secs + 240)) python3 -m experiments.train $cfg --workdir "runs/$run" \
      --time_limit "$secs" > "$OUT/train_$run.log" 2>&1
    phase "train rc=$?"; tr '\r' '\n' < "$OUT/train_$run.log" | grep -v "^train:" | tail -n 8
    mkdir -p "$OUT/$run"; cp "runs/$run"/{metrics.jsonl,config.json} "$OUT/$run/" 2>/dev/null
    ls "runs/$run/ckpt" ;;
  eval)
    run=$2; secs=${3:-500}; mkdir -p "$OUT/$run"
    phase "eval $run, sampled (config as trained), with expert and random"
    timeout "$secs" python3 -m experiments.evaluate --workdir "runs/$run" > "$OUT/$run/eval_sample.log" 2>&1
    phase "eval rc=$?"; logtail "$OUT/$run/eval_sample.log" 10
    cp -r "runs/$run/eval" "$OUT/$run/sample"; cp -r "runs/$run/videos" "$OUT/$run/" 2>/dev/null
    python3 -m experiments.publish --workdir "runs/$run" --name "$run" --root "$OUT/publish" \
      --command "bash scripts/gpu_act.sh train $run SECONDS; bash scripts/gpu_act.sh eval $run" > /dev/null
    # Greedy: the same checkpoint under a copy of the run whose only change is eval.decoding.
    rm -rf "runs/${run}_greedy"; mkdir -p "runs/${run}_greedy"
    cp -r "runs/$run"/{ckpt,config.json} "runs/${run}_greedy/"
    python3 - "runs/${run}_greedy/config.json" <<'EOF'
import json, sys
c = json.load(open(sys.argv[1])); c['eval']['decoding'] = 'greedy'; c['eval']['videos'] = 1
json.dump(c, open(sys.argv[1], 'w'), indent=2)
EOF
    phase "eval $run, greedy"
    timeout "$secs" python3 -m experiments.evaluate --workdir "runs/${run}_greedy" --nobaselines \
      > "$OUT/$run/eval_greedy.log" 2>&1
    phase "eval rc=$?"; logtail "$OUT/$run/eval_greedy.log" 10
    cp -r "runs/${run}_greedy/eval" "$OUT/$run/greedy"
    cp "runs/${run}_greedy/videos/agent_go.gif" "$OUT/$run/videos/agent_go_greedy.gif" 2>/dev/null
    last=$(ls "runs/$run/ckpt" | grep -E '^[0-9]+$' | sort -n | tail -n 1)  # small: bring it back
    [ -n "$last" ] && tar czf "$OUT/$run/ckpt_$last.tgz" -C "runs/$run" "ckpt/$last" && phase "ckpt $last" ;;
  oneshot)
    run=$2; bash "$0" train "$run" "$3"; mkdir -p "$OUT/$run"
    last=$(ls "runs/$run/ckpt" | grep -E '^[0-9]+$' | sort -n | tail -n 1)
    [ -n "$last" ] && tar czf "$OUT/$run/ckpt_$last.tgz" -C "runs/$run" "ckpt/$last" config.json
    for dec in greedy sample; do
      left=$(( $4 - ($(date +%s) - t0) - 10 )); [ "$left" -gt 30 ] || break
      phase "eval $run $dec, agent only, $left s left"
      rm -rf "runs/${run}_$dec"; mkdir -p "runs/${run}_$dec"; cp -r "runs/$run"/{ckpt,config.json} "runs/${run}_$dec/"
      python3 -c "import json,sys; p=sys.argv[1]; c=json.load(open(p)); c['eval']['decoding']=sys.argv[2]; json.dump(c,open(p,'w'),indent=2)" "runs/${run}_$dec/config.json" $dec
      timeout "$left" python3 -m experiments.evaluate --workdir "runs/${run}_$dec" --nobaselines \
        > "$OUT/$run/eval_$dec.log" 2>&1
      phase "eval rc=$?"; logtail "$OUT/$run/eval_$dec.log" 8
      cp -r "runs/${run}_$dec/eval" "$OUT/$run/$dec" 2>/dev/null; cp -r "runs/${run}_$dec/videos" "$OUT/$run/videos_$dec" 2>/dev/null
    done ;;
  *) echo "usage: $0 train RUN SECONDS [flags] | eval RUN [SECONDS] | oneshot RUN TRAIN_S TOTAL_S"; exit 2 ;;
esac
