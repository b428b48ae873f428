#!/bin/bash
# One GPU window (issue 16; replaces gpu_issue7.sh): run from the repo root on the device, carry .whl.
#   bash scripts/gpu.sh all [SECONDS]         # <= SECONDS (570) cold: env-steps/s of both
#                                             # backends, baseline MFU, the playroom recipe trained
#                                             # on the stream, scored on six probes, published
#                                             # (MIA_GPU_DRY=1: the same on the CPU, tiny sizes)
#   bash scripts/gpu.sh figures               # <= 8.5 min: the baseline step's compile and MFU,
#                                             # kinematic env-steps/s, the stream's compile and rate
#   bash scripts/gpu.sh transfer_gate         # <= 14 min: the expert gate of clear and the drum
#                                             # (512 games) and traces of failed clear games, default
#                                             # and tiny houses; the clear probe on two seed ranges
#   bash scripts/gpu.sh bench                 # <= 6 min: env and render, MJX env-steps/s, train MFU
#                                             # at batch 32 (profiled), soak, MFU at batch 128
#   bash scripts/gpu.sh envs                  # <= 3 min: the env-steps/s of both backends alone
#   bash scripts/gpu.sh mjx_env               # <= 9 min: both backends' env-steps/s at 4,096 and
#                                             # 16,384; MJX soak 256 x 1,000, seeds 0-2
#   bash scripts/gpu.sh env_both [SECONDS]    # <= 4 min: both backends' env-steps/s at 4,096 and
#                                             # 16,384, side by side, alone (budget nearly spent)
#   bash scripts/gpu.sh mjx_all               # <= 9.7 min: env-steps/s as mjx_env, soak seed 0, gate
#   bash scripts/gpu.sh mjx                   # <= 9.5 min: expert gate (512 games a prompt), the
#                                             # six probes (100 episodes), expert and random, MJX
#   bash scripts/gpu.sh train RUN SECONDS [VARIANT]  # mia.py:VARIANT (default gpu_window) in runs/RUN;
#                                             # a later call of the same lease resumes from runs/RUN
#   bash scripts/gpu.sh sweep [SECONDS]       # <= SECONDS + 4 min: issue 33's playroom levers, one
#                                             # arm each, trained at once, go / lift probes
#   bash scripts/gpu.sh walk [SECONDS] [STEPS]  # <= SECONDS + 4 min: the expert's walking style,
#                                             # strafing vs forward, one arm each, at once
#   bash scripts/gpu.sh eval RUN NAME [SECONDS]      # six probes (agent, expert, random), curve,
#                                             # videos; publish as NAME
# A 30-minute window, less the machine's start (1-3 min): bench (<= 6 min); train w1 400 (<= 9.2
# min with the 150-s margin for start, stream compile and the last checkpoint); eval w1
# gpu_window_1 300: ~22 min of calls. With less time, envs alone. runs/ (git-ignored) is kept
# between the calls of one lease: checkpoints, XLA compilation cache
# (JAX_COMPILATION_CACHE_DIR=runs/jaxcache, set by scripts/device_setup.sh).
# At most 8 files come back through $OUT, so this writes at most 5: gpu.txt, phases.txt,
# bench.jsonl (every figure, appended as soon as it exists), logs.tgz (repacked after every phase,
# so a call cut short keeps what finished) and RUN.tgz / NAME.tgz (metrics, config, results).
# `timeout -k 20`: the trainer takes SIGTERM as "stop after this step", which never comes in a
# compile (seen on the CPU, 2026-12-17), so a stuck call is killed 20 s later.
t0=$(date +%s)
if [ -n "${MIA_GPU_DRY:-}" ]; then  # the CPU rehearsal (tests/test_gpu_script.py): no wheels
  echo "dry run on $(uname -n)" > "$OUT/gpu.txt"
else
  source scripts/device_setup.sh > "$OUT/gpu.txt" 2>&1 || { cat "$OUT/gpu.txt"; exit 1; }
fi
mkdir -p runs/logs
phase() { echo "[$(($(date +%s) - t0)) s] $*" | tee -a "$OUT/phases.txt"; }
pack() { tar czf "$OUT/logs.tgz" -C runs logs; }
# logtail FILE [LINES]: a log's last whole lines, progress bars' carriage returns made newlines
# (a byte-count tail can cut a bar's multi-byte character in half: not UTF-8 any more).
logtail() { tr '\r' '\n' < "$1" | grep -v '^[[:space:]]*$' | tail -n "${2:-20}"; }
# bench_one SECONDS NAME COMMAND...: JSON lines of stdout -> $OUT/bench.jsonl, the rest -> logs.
bench_one() {
  local secs=$1 name=$2; shift 2
  phase "$name (limit $secs s)"
  timeout -k 20 "$secs" "$@" 2>> "runs/logs/$name.log" | tee -a "runs/logs/$name.log" \
    | grep --line-buffered '^{' >> "$OUT/bench.jsonl"
  phase "$name rc=${PIPESTATUS[0]}"; pack
}
# The MJX runs of issue 17, each with its time limit: both backends side by side at 4,096 and
# 16,384, the full-size MJX soak for one seed, the 512-game gate (one JSON line per prompt type).
env_both() {
  bench_one "$1" env_both python3 benchmarks/bench_env.py --physics mjx,kinematic \
    --batch-sizes 4096,16384 --steps 20 --skip-render --device-agnostic
}
soak_mjx() {
  bench_one "$1" "soak_mjx$2" python3 benchmarks/soak_physics.py --physics mjx --houses 256 \
    --steps 1000 --chunk 250 --seed "$2" --out "runs/logs/soak_mjx$2.json"
}
gate_mjx() {
  bench_one "$1" gate_mjx python3 benchmarks/bench_expert_gate.py --physics mjx --games 512 \
    --batch 512
}
# env_figures: both backends' env-steps/s (the kinematic one with its render): wanted first.
env_figures() {
  bench_one 45 env python3 benchmarks/bench_env.py --batch-sizes 4096 --steps 50 --frames 5 \
    --device-agnostic
  bench_one 120 env_mjx python3 benchmarks/bench_env.py --physics mjx --batch-sizes 4096 \
    --steps 20 --skip-render --device-agnostic
}
case "$1" in
  all)  # issue 34's one cold call: every GPU figure and a scored agent in <= SECONDS (570) from
    # the script's start, most-wanted first so that a call cut short keeps what finished: both
    # backends' env-steps/s at batch 4,096 (kinematic with render, then MJX); the baseline train
    # step's MFU; the playroom recipe (12x9 tokens, the expert walking ahead and pressing on a
    # frame, grab edges x10, sub-step feedback) trained on the on-device expert stream for what is
    # left less a 3-minute reserve; then its six probes (agent, expert, random) and the publish.
    # MIA_GPU_DRY=1 runs the same phases at tiny sizes on the CPU (tests/test_gpu_script.py).
    # Measured cold on an H100 (jax 0.11.2, benchmarks/results/gpu_all_h100.jsonl): the kinematic
    # bench still compiling at 45 s, MJX 70 s (57 s of it the first call), the baseline step
    # still compiling at 90 s, the recipe's stream + step compiles 150 s before its first step,
    # the probes 126 s: the compiles fill the call, hence these limits (and issue 34's first part).
    deadline=$((t0 + ${2:-570}))
    # size DRY GPU: the CPU rehearsal's value (sizes, and limits for CPU compiles) or the GPU's
    size() { if [ -n "${MIA_GPU_DRY:-}" ]; then echo "$1"; else echo "$2"; fi; }
    house=$(size tiny default)
    bench_one "$(size 400 90)" env python3 benchmarks/bench_env.py --config "$house" \
      --batch-sizes "$(size 8 4096)" --steps "$(size 2 50)" --frames "$(size 1 5)" \
      --repeats "$(size 1 3)" --device-agnostic
    bench_one "$(size 600 120)" env_mjx python3 benchmarks/bench_env.py --config "$house" --physics mjx \
      --batch-sizes "$(size 4 4096)" --steps "$(size 2 20)" --skip-render --device-agnostic
    bench_one "$(size 400 150)" train_mfu python3 benchmarks/bench_train.py --config "$(size tiny baseline)" \
      --steps "$(size 2 10)" --warmup "$(size 1 3)"
    left=$((deadline - $(date +%s) - 180)); [ "$left" -gt 60 ] || left=60
    phase "train the playroom recipe for $left s (compile included)"
    timeout -k 20 "$left" python3 -m experiments.train --config experiments/configs/mia.py:playroom \
      --config.data.source=stream --config.model.vision_strides='(2,2,2,1)' \
      --config.env.expert_walk_ahead=0.6 --config.env.expert_press_on_frame=True \
      --config.data.window_offsets=False --config.loss.grab_edge=10 --config.model.substep_feedback=True \
      --config.model.feedback_keys="('grab',)" \
      --config.train.batch_size="$(size 2 32)" --config.train.steps="$(size 3 30000)" \
      --config.train.probe_every=0 \
      --config.eval.episodes="$(size 2 50)" --config.eval.batch_size="$(size 2 50)" \
      $(size "--config.eval.probes=('lift',) --config.eval.videos=0" "") \
      --time_limit $((left - $(size 0 150))) --workdir runs/all_agent \
      > runs/logs/train_all_agent.log 2>&1
    phase "train rc=$?"; pack
    left=$((deadline - $(date +%s) - 20)); [ "$left" -gt 30 ] || left=30
    phase "probes of the agent, expert and random (limit $left s)"
    timeout -k 10 "$left" python3 -m experiments.evaluate --workdir runs/all_agent \
      > runs/logs/eval_all_agent.log 2>&1
    phase "eval rc=$?"; logtail runs/logs/eval_all_agent.log
    python3 -m experiments.publish --workdir runs/all_agent --name gpu_all --root runs/publish \
      --command "bash scripts/gpu.sh all" > runs/logs/publish_all.log 2>&1
    phase "publish rc=$?"
    tar czf "$OUT/gpu_all.tgz" -C runs publish/gpu_all all_agent/metrics.jsonl \
      all_agent/config.json all_agent/eval 2> /dev/null
    pack; phase "all done"; cat "$OUT/bench.jsonl" ;;
  figures)  # issue 34's GPU figures with room for the cold compiles that cut the `all` call's
    # phases short (gpu_all_h100.jsonl): the baseline step's compile and MFU (profiled), the
    # kinematic backend's env-steps/s at 4,096 with its render, the expert stream's compile and rate
    bench_one 220 train_mfu python3 benchmarks/bench_train.py --config baseline --steps 10 \
      --warmup 3 --profile runs/profile_b32
    bench_one 130 env python3 benchmarks/bench_env.py --batch-sizes 4096 --steps 50 --frames 5 \
      --repeats 3 --device-agnostic
    bench_one 150 stream python3 benchmarks/bench_data.py stream --env default --batch 512 \
      --seq-len 10 --calls 3
    phase "figures done"; cat "$OUT/bench.jsonl" ;;
  bench)  # most-wanted first: a call cut short by its limit still brings back the earlier figures
    env_figures
    bench_one 70 train_b32 python3 benchmarks/bench_train.py --config baseline --steps 10 \
      --profile runs/profile_b32
    bench_one 30 soak python3 benchmarks/soak_physics.py --houses 256 --steps 1000 --chunk 250 \
      --out runs/logs/soak.json
    bench_one 90 train_b128 python3 benchmarks/bench_train.py --config baseline --steps 5 \
      --batch_size 128 --profile runs/profile_b128
    # Measured on an H200 on 2026-12-16 and not repeated here (python3 benchmarks/...):
    #   bench_train.py --config baseline --steps 10 --onehot_embed 1 (mfu.md), and
    #   bench_data.py stream --env default --batch 512 --seq-len 10 --calls 3.
    phase "bench done"; tail -n 30 "$OUT/bench.jsonl" ;;
  envs)  # the first two figures of `bench` alone (a short window): both backends' env-steps/s
    env_figures
    phase "envs done"; cat "$OUT/bench.jsonl" ;;
  mjx_env)  # issue 17 on the GPU, part 1: both backends' env-steps/s at 4,096 and 16,384 side by
    # side, then the full-size MJX soak (256 houses x 1,000 steps, default house) on seeds 0, 1, 2
    env_both 240
    for s in 0 1 2; do soak_mjx 110 "$s"; done
    phase "mjx_env done"; tail -n 30 "$OUT/bench.jsonl" ;;
  env_both)  # the least device time (~4 min with the start): both backends side by side only
    env_both "${2:-240}"
    phase "env_both done"; cat "$OUT/bench.jsonl" ;;
  mjx_all)  # one call for a short window: env-steps/s, one soak seed, the gate (prompt lines as
    # they finish), in this order
    env_both 150; soak_mjx 90 0; gate_mjx 320
    phase "mjx_all done"; tail -n 30 "$OUT/bench.jsonl" ;;
  transfer_gate)  # issue 38 on the GPU, most-wanted first: the expert gate of the transfer
    # prompts (clear, the drum's colour and lift), 512 games each, and step traces of the first
    # three failed clear games, on the default house, then the tiny one; then the expert's clear
    # probe on two seed ranges (100 episodes each) on both
    for house in default tiny; do
      bench_one "$([ $house = default ] && echo 150 || echo 110)" "gate_$house" \
        python3 benchmarks/bench_expert_gate.py --config $house --prompts clear,drum_color,drum_lift \
        --games 512 --batch 512
      ids=$(python3 -c "import json,sys; r=[json.loads(l) for l in open(sys.argv[1]) if '\"prompt\": \"clear\"' in l]; print(','.join(map(str, r[-1]['failures'][:3])) if r else '')" "runs/logs/gate_$house.log")
      [ -n "$ids" ] && bench_one 90 "trace_$house" python3 benchmarks/trace_gate_game.py \
        --prompt clear --config $house --ids "$ids"
    done
    for house in default tiny; do
      for seed in 0 777; do
        bench_one 70 "probe_${house}_$seed" python3 -m playhouse_mjx.evaluate --policy expert \
          --probes clear --episodes 100 --config $house --seed $seed --no-progress \
          --out "runs/logs/probe_${house}_$seed"
      done
    done
    phase "transfer_gate done"; cat "$OUT/bench.jsonl" ;;
  mjx)  # issue 17 on the GPU: the expert gate and the expert's six probes with physics='mjx'
    gate_mjx 280
    bench_one 200 probes_mjx python3 benchmarks/bench_probes.py --physics mjx --episodes 100
    bench_one 90 probes_mjx_random python3 benchmarks/bench_probes.py --physics mjx \
      --policy random --episodes 100
    phase "mjx done"; tail -n 30 "$OUT/bench.jsonl" ;;
  train)
    run=$2; secs=$3; variant=${4:-gpu_window}; cfg=""
    [ -f "runs/$run/config.json" ] || cfg="--config experiments/configs/mia.py:$variant"
    phase "train $run for $secs s (${cfg:-resume})"
    # shellcheck disable=SC2086  # $cfg is two words or none
    timeout -k 20 $((secs + 150)) python3 -m experiments.train $cfg --workdir "runs/$run" \
      --time_limit "$secs" > "runs/logs/train_$run.log" 2>&1
    phase "train rc=$?"; logtail "runs/logs/train_$run.log" 40 | grep -v "^train:" | tail -n 8
    tar czf "$OUT/$run.tgz" -C runs "$run/metrics.jsonl" "$run/config.json" 2> /dev/null
    pack; ls "runs/$run/ckpt" ;;
  sweep)  # issue 33's levers side by side: the playroom agent (12x9 tokens) and one change per
    # arm, trained at once on the one GPU from the on-device expert stream for SECONDS each, then
    # scored on 100 go and 100 lift episodes (the trainer's final probe, `probe/*` in metrics.jsonl).
    # Measured (H100, benchmarks/results/sweep_playroom_h100.jsonl): ~190 s of compile, then only
    # ~6 steps/s per arm at batch 8 (latency-bound, four processes on one GPU): a 270-s call
    # reaches ~550 steps, too few to tell the arms apart. The 2-core CPU runs 4 steps/s alone.
    secs=${2:-300}
    # (each arm names vision_strides once: a tuple given twice is concatenated by the flag parser)
    base=(--config experiments/configs/mia.py:playroom --config.data.source=stream
          --config.train.probe_every=1000000 --config.train.probe_episodes=100 --time_limit "$secs")
    r12="--config.model.vision_strides=(2,2,2,1)"
    declare -A arms=(
      [r12]="$r12"
      [r24]="--config.model.vision_strides=(2,2,1,1)"
      [w128]="$r12 --config.model.width=128 --config.model.vision_channels=(16,32,64,64) --config.model.memory_sizes=(256,) --config.model.move_lstm=128 --config.model.head_hidden=(128,) --config.model.cr_hidden=(128,)"
      [b32]="$r12 --config.train.batch_size=32")
    for a in "${!arms[@]}"; do
      phase "sweep arm $a: ${arms[$a]}"
      # shellcheck disable=SC2086  # each arm's overrides are separate words
      XLA_PYTHON_CLIENT_MEM_FRACTION=0.2 timeout -k 20 $((secs + 200)) python3 -m experiments.train \
        "${base[@]}" ${arms[$a]} --workdir "runs/sweep_$a" > "runs/logs/train_sweep_$a.log" 2>&1 &
    done
    wait; phase "sweep trained"
    for a in "${!arms[@]}"; do
      echo "$a $(grep '"probe/go"' "runs/sweep_$a/metrics.jsonl" | tail -n 1 | cut -c 1-400)"
    done | tee -a "$OUT/phases.txt"
    tar czf "$OUT/sweep.tgz" -C runs $(cd runs && ls -d sweep_*/metrics.jsonl sweep_*/config.json) \
      2> /dev/null
    pack; phase "sweep done" ;;
  walk)  # the expert's walking style (env.expert_walk_ahead 0: strafing, 0.6: forward, facing its
    # way) at once on the one GPU: the playroom agent (12x9 tokens, batch 32) from the on-device
    # stream, STEPS steps or SECONDS each, then 100 go and 100 lift episodes (`probe/*`).
    # Measured (H200, benchmarks/results/walk_playroom_h200.jsonl): ~9.5 steps/s per arm at batch
    # 32 once compiled, ~1,140 steps in a 300-s call: both arms still at the random policy.
    secs=${2:-330}; steps=${3:-3000}
    for wa in 0.0 0.6; do
      phase "walk arm $wa"
      XLA_PYTHON_CLIENT_MEM_FRACTION=0.4 timeout -k 20 $((secs + 240)) python3 -m experiments.train \
        --config experiments/configs/mia.py:playroom --config.data.source=stream \
        --config.model.vision_strides='(2,2,2,1)' --config.train.batch_size=32 \
        --config.train.steps="$steps" --config.train.probe_every=1000000 \
        --config.train.probe_episodes=100 --config.env.expert_walk_ahead="$wa" --time_limit "$secs" \
        --workdir "runs/walk_$wa" > "runs/logs/train_walk_$wa.log" 2>&1 &
    done
    wait; phase "walk trained"
    for wa in 0.0 0.6; do
      echo "$wa $(grep '"probe/go"' "runs/walk_$wa/metrics.jsonl" | tail -n 1 | cut -c 1-600)"
    done | tee -a "$OUT/phases.txt"
    tar czf "$OUT/walk.tgz" -C runs walk_0.0/metrics.jsonl walk_0.0/config.json \
      walk_0.6/metrics.jsonl walk_0.6/config.json 2> /dev/null
    pack ;;
  eval)
    run=$2; name=$3; secs=${4:-400}
    phase "eval $run (limit $secs s)"
    timeout -k 20 "$secs" python3 -m experiments.evaluate --workdir "runs/$run" --curve \
      > "runs/logs/eval_$run.log" 2>&1
    phase "eval rc=$?"; logtail "runs/logs/eval_$run.log"; pack
    python3 -m experiments.publish --workdir "runs/$run" --name "$name" --root runs/publish \
      --command "bash scripts/gpu.sh train $run SECONDS (one or more calls of one lease), then bash scripts/gpu.sh eval $run $name" \
      > "runs/logs/publish_$run.log" 2>&1
    phase "publish rc=$?"
    tar czf "$OUT/$name.tgz" -C runs "publish/$name" "$run/metrics.jsonl" "$run/config.json" \
      "$run/eval" 2> /dev/null
    pack; phase "eval done" ;;
  *) echo "usage: $0 all [SECONDS] | bench | envs | env_both [SECONDS] | mjx_env | mjx_all | mjx | train RUN SECONDS [VARIANT] | sweep [SECONDS] | walk [SECONDS] [STEPS] | eval RUN NAME [SECONDS]"; exit 2 ;;
esac
