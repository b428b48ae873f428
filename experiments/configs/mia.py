# python -m experiments.run --config experiments/configs/mia.py:baseline --workdir runs/baseline
"""MIA agent configs: the paper's baseline, the Figure 3B ablations and the Figure 4 size presets.

Widths the paper states: ResNet strides (1, 1, 2, 2), 20 3x3 convs, 24x18x512 output; MMT 4 layers,
8 heads, 512; memory 2x1024 LSTM; language policy 4 layers, 8 heads, 256; vocab 4000.
Widths it does not state were chosen here to land on its parameter counts (within 10%):
ResNet stage channels (32, 64, 128, 320) then a 1x1 projection to 512; movement LSTM 1024;
head MLPs one hidden layer of 512; action embeddings 32; ternary LSTM 128; CR discriminator
one hidden layer of 512. The flat agent (66M in the paper vs 57M) has no movement LSTM; to
match its count its memory LSTM is 2x1472 (the paper does not say where its extra parameters
are). Size presets scale the MMT / memory / ResNet widths.
"""
from __future__ import annotations

import ml_collections

from playhouse_mjx import config as env_config

ABLATIONS = ('no_vision', 'no_language', 'no_cr', 'flat')
VARIANTS = ('baseline', *ABLATIONS, 'low_res', 'size_5m', 'size_16m', 'size_56m', 'size_121m',
            'tiny', 'cpu', 'playroom', 'gpu', 'gpu_window', 'overfit',
            *(f'gpu_{a}' for a in ABLATIONS))

DAGGER = dict(rounds=0, episodes=200, batch=50, steps=2_000, beta=0.0)  # rounds 0: no DAgger


def _model():
  return ml_collections.ConfigDict(
      dict(
          use_vision=True,
          use_language=True,
          use_cr=True,
          hierarchical=True,
          vision_channels=(32, 64, 128, 320),
          vision_strides=(1, 1, 2, 2),
          vision_blocks=2,
          width=512,
          mmt_layers=4,
          mmt_heads=8,
          mlp_ratio=4,
          memory_sizes=(1024, 1024),
          move_lstm=1024,
          head_hidden=(512,),
          action_embed=32,
          ternary_lstm=128,
          lang_width=256,
          lang_layers=4,
          lang_heads=8,
          cr_hidden=(512,),
          onehot_embed=False,  # True: vocab lookups as one-hot matmuls (see mia_jax.layers.Embed)
          # True (not the paper): each internal movement step sees the action chosen at the one
          # before (mia_jax.model.SubstepFeedback); hierarchical agents only
          substep_feedback=False,
          feedback_keys=('move_noop', 'grab', 'move', 'look'),  # what it feeds back
      ))


def _base():
  c = ml_collections.ConfigDict()
  c.variant = 'baseline'
  # XLA's CPU optimisation level (0-3; 3 = XLA's default) of the env-side programs: expert data
  # generation and the probe evaluation (not the train step). On the 2-core machine level 1
  # compiled the env's step faster than 3 and ran as fast; 0 compiled faster still but ran ~4x
  # slower (benchmarks/bench_cpu_opt_level.py). Ignored on GPU.
  c.xla_cpu_opt_level = 1
  c.model = _model()
  c.loss = ml_collections.ConfigDict(
      dict(
          move_noop=1.0,
          move=1.0,
          look=1.0,
          rotate=1.0,
          push_pull=1.0,
          grab=1.0,
          text_noop=1.0,
          text=1.0,
          cr=1.0,
          bin_sigma=0.0,  # > 0: Gaussian-smoothed move / look targets, sigma in bins
          grab_edge=1.0))  # weight of the grab head at presses and releases (1: the paper)
  c.train = ml_collections.ConfigDict(
      dict(
          steps=100_000,
          batch_size=32,
          unroll=16,
          lr=3e-4,
          warmup=1_000,
          decay='cosine',
          end_lr_frac=0.1,
          weight_decay=0.01,
          clip=1.0,
          b1=0.9,
          b2=0.95,
          bf16=True,
          grad_accum=1,
          carry_state=False,
          burn_in=0,
          ckpt_every=2_000,
          keep=3,
          log_every=100,
          val_every=2_000,
          val_batches=8,
          seed=0,
          async_ckpt=True,
          text_rows=1.0,  # share of macro steps the language policy trains on (speaking first)
          flat_optimizer=True,  # Adam on concatenated vectors: faster compile (make_optimizer)
          prefetch=2,  # batches read ahead in a background thread (0 = read in the step's loop)
          # Closed-loop probe success during training (`probe/<name>` in metrics.jsonl and
          # TensorBoard): every `probe_every` steps (0 = never) and at the end, `probe_episodes`
          # episodes of each of `probes`, decoded as `eval.decoding`; compiled once per run.
          probe_every=0,
          probe_episodes=32,
          probes=('go', 'lift')))
  # The Playhouse config of the run's data and probes (its house, episode length, drum / clear
  # switches, expert knobs): `--config.env.num_objects=8` etc.; validated before any work.
  c.env = env_config.default_config()
  c.data = ml_collections.ConfigDict(
      dict(
          source='disk',
          episodes=10_000,
          val_episodes=200,
          fraction=1.0,
          seed=0,
          dir='',  # where generate writes / train reads the data sets; '' = WORKDIR/data
          # Decoded episodes the disk loader keeps in memory (frames stay zlib-compressed, ~2 MB
          # per 600-step episode): a set that fits is read from disk once.
          cache_mb=4096,
          # What generate (and DAgger rounds) write: both formats, so tf.data (`as_dataset()`) can
          # read the sets too, or ('array_record',) alone where disk is tight (the TFRecord copy
          # is uncompressed: 1.7-2.7x the ArrayRecord bytes in the sets tried; the loader and
          # `as_data_source()` read ArrayRecord).
          file_formats=('array_record', 'tfrecord'),
          # Each training window starts at a random offset o in 0..7 env steps (the paper's
          # augmentation), so its frames fall on steps t % 8 == o. False: o = 0, frames on t % 8 ==
          # 0 as in closed loop, which an expert timed to frames (`env.expert_press_on_frame`,
          # `env.expert_aim_per_frame`) needs: with offsets its presses land on a random sub-step.
          window_offsets=True,
          gen_batch=8))  # episodes generated in parallel (one vmapped batch) by generate
  # DAgger (`python -m experiments.dagger`, after experiments.train): `rounds` rounds, each rolls
  # the current agent out for `episodes` episodes (`batch` at a time) of the run's house with the
  # scripted expert labelling every state it visits (`beta`: share of macro steps the expert
  # drives instead), then trains `steps` more steps on the run's data plus every round so far.
  # rounds = 0: plain BC + CR, the paper.
  c.dagger = ml_collections.ConfigDict(DAGGER)
  c.eval = ml_collections.ConfigDict(
      dict(
          probes=('go', 'lift', 'position', 'color', 'count', 'exist'),
          episodes=100,
          batch_size=32,
          decoding='sample',
          temperature=1.0,  # 'sample' softmax(logits / temperature) or 'greedy'
          # With 'sample': heads that take the argmax anyway, e.g. ('grab',): a held button that
          # a sampled head releases now and then (names: mia_jax.heads.GREEDY_HEADS).
          greedy_heads=(),
          seed=1234,
          videos=2,  # probes with GIFs (agent and expert)
          curve_episodes=0))  # episodes per probe at earlier checkpoints (--curve); 0 = episodes
  return c


def _scale(c, channels, width, heads, memory, move, lang_width, lang_layers, cr, hidden):
  m = c.model
  m.vision_channels, m.width, m.mmt_heads = channels, width, heads
  m.memory_sizes, m.move_lstm = memory, move
  m.lang_width, m.lang_layers, m.cr_hidden, m.head_hidden = lang_width, lang_layers, cr, hidden
  return c


def get_config(arg: str | None = None) -> ml_collections.ConfigDict:
  """`arg` names a variant (see VARIANTS); default 'baseline'."""
  arg = arg or 'baseline'
  if arg not in VARIANTS:
    raise ValueError(f'unknown mia config variant {arg!r}; valid variants: {", ".join(VARIANTS)}')
  c = _base()
  c.variant = arg
  m = c.model
  if arg in {f'gpu_{a}' for a in ABLATIONS}:  # an ablation under the one-GPU budget of `gpu`
    ablation = get_config(arg[len('gpu_'):])  # (Figure 3B)
    c.model = ablation.model
    _gpu(c)
  elif arg == 'no_vision':
    m.use_vision = False
  elif arg == 'no_language':
    m.use_language = False
  elif arg == 'no_cr':
    m.use_cr = False
  elif arg == 'flat':
    m.hierarchical = False
    m.memory_sizes = (1472, 1472)
  elif arg == 'low_res':
    m.vision_strides = (2, 2, 2, 2)  # 96x72 -> 6x5
  elif arg == 'size_5m':
    _scale(c, (16, 32, 64, 96), 128, 4, (256, 256), 192, 128, 2, (128,), (128,))
  elif arg == 'size_16m':
    _scale(c, (24, 48, 96, 192), 256, 8, (512, 512), 384, 192, 2, (256,), (256,))
  elif arg == 'size_121m':
    _scale(c, (48, 96, 192, 448), 768, 12, (1536, 1536), 1536, 384, 4, (768,), (768,))
  elif arg == 'tiny':
    _scale(c, (4, 8, 8, 16), 32, 2, (64,), 32, 32, 1, (32,), (32,))
    m.vision_strides = (2, 2, 2, 2)
    m.vision_blocks = 1
    m.mmt_layers = 1
    m.action_embed, m.ternary_lstm = 8, 16
    c.train.update(steps=200,
                   batch_size=4,
                   unroll=4,
                   lr=1e-3,
                   warmup=20,
                   bf16=False,
                   ckpt_every=100,
                   keep=2,
                   log_every=20,
                   val_every=100,
                   val_batches=2,
                   text_rows=0.25)
    c.env = env_config.tiny_config()
    c.data.update(episodes=16, val_episodes=4)
    c.eval.update(episodes=4, batch_size=4)
  elif arg == 'cpu':
    _cpu(c)
  elif arg == 'playroom':
    _playroom(c)
  elif arg == 'overfit':
    _overfit(c)
  elif arg == 'gpu':
    _gpu(c)
  elif arg == 'gpu_window':
    _gpu_window(c)
  return c


def _cpu(c):
  """The issue-7 question at CPU scale (no GPU needed): a ~1M agent with 6x5 vision trained on a
  disk set of tiny-house demonstrations on a 2-core machine for about an hour (pass --time_limit;
  `steps` is an upper bound): ~9 GFLOP and 1-1.7 s per step there. Shows whether the pipeline learns,
  not the paper's numbers: size_5m widths with the same vision cost 136 GFLOP per 128
  observations (55 s per step on the loaded 2-core machine, bench_train.py)."""
  _scale(c, (8, 16, 32, 32), 64, 4, (128,), 64, 64, 1, (64,), (64,))
  m = c.model
  m.vision_strides, m.vision_blocks, m.mmt_layers = (2, 2, 2, 2), 1, 1  # 96x72 -> 6x5 tokens
  m.action_embed, m.ternary_lstm = 8, 16
  c.train.update(steps=100_000,
                 batch_size=8,
                 unroll=8,
                 lr=1e-3,
                 warmup=100,
                 bf16=False,
                 ckpt_every=200,
                 keep=10,
                 log_every=25,
                 val_every=200,
                 val_batches=4,
                 text_rows=0.25)
  c.env = env_config.tiny_config()
  c.data.update(episodes=500, val_episodes=50, gen_batch=100, dir='runs/data_cpu')
  c.eval.update(episodes=100, batch_size=100, curve_episodes=50)


def _playroom(c):
  """The first rung of the house ladder (one room, 4 objects; playhouse_mjx.playroom_config): the
  `cpu` agent trained on the 2-core machine in <= 2 h (`--time_limit`; `steps` sets the cosine's
  length to what ~0.18 s a step fits in 90 minutes). The data's setter instructs until the episode ends
  (`env.instr_per_episode` 40 instead of the preset's 1, which leaves most of a 30-s episode idle
  after the one instruction); probes are the preset's own (one instruction, the probe's limit)."""
  _cpu(c)
  c.env = env_config.playroom_config()
  c.env.instr_per_episode = 40
  c.loss.bin_sigma = 1.5
  c.train.update(steps=30_000,
                 warmup=300,
                 ckpt_every=1_000,
                 keep=5,
                 log_every=100,
                 val_every=1_000,
                 probe_every=5_000)
  c.data.update(episodes=1_000, val_episodes=50, gen_batch=100, dir='runs/data_playroom')


def _overfit(c):
  """`python -m experiments.overfit`: memorise a few whole tiny-house episodes, then replay them
  closed loop (the action path's end-to-end check; tests/test_overfit.py runs a smaller one)."""
  _cpu(c)
  c.train.update(steps=3_000, lr=1e-3, warmup=20, decay='constant', weight_decay=0.0)
  c.env = env_config.tiny_config()
  c.eval.update(decoding='greedy')  # greedy is always replayed; 'sample' adds a sampled replay
  c.overfit = ml_collections.ConfigDict(
      dict(episodes=2, target_acc=0.99, check_every=50, compare_macro=8, progress=True))


def _gpu(c):
  """Baseline-sized, bf16, streamed from the expert on the device (issue 7): one GPU, chained
  <=10-minute calls (`scripts/gpu.sh train RUN SECONDS gpu`); `steps` is an upper bound, calls
  stop on time."""
  c.train.update(steps=3_000,
                 batch_size=32,
                 unroll=16,
                 warmup=200,
                 ckpt_every=500,
                 keep=4,
                 log_every=50,
                 val_every=500,
                 val_batches=4)
  c.env = env_config.tiny_config()
  c.data.update(source='stream', episodes=2_000, val_episodes=50)
  c.eval.update(episodes=100, batch_size=100)  # one vmapped batch per probe on the GPU


def _gpu_window(c):
  """The most behaviour from ~20 minutes of one H100 (issue 16; `scripts/gpu.sh train RUN S`, two
  back-to-back calls of one lease, then `eval`): size_16m widths (16.1 M parameters, full-res
  vision) at batch 64 x 16, bf16, streamed from the on-device expert, stopped by --time_limit.

  Why this size. Measured (benchmarks/results): the baseline step (57.2 M, batch 32 x 16) costs
  23.6 TFLOP and ran at 0.096 s on an H200 (24.8 % MFU, train_step_h200.jsonl); the
  stream makes 529 k env-steps/s on an H200 (stream_h200.jsonl), ~10 ms per batch-32
  step. Analytic FLOPs per observation (`bench_compile.py --flops`, flops_cpu.jsonl):
  baseline 46.1 G, size_16m 18.3 G, size_5m 6.6 G, low_res 9.5 G.
  Estimated, not measured (no GPU step time exists for any size but the baseline): at the
  baseline's MFU a 16 M step of batch 64 x 16 (18.8 TFLOP) takes ~0.08 s, so ~1,000 s of
  training after compile sees ~12 k steps = 12 M observations (98 M agent frames), 2.5x the
  observations of the baseline in the same time; a narrower model runs at a lower MFU, so
  size_5m would gain less than its 7x fewer FLOPs, and low_res (6x5 visual tokens) gives up
  the visual detail the go / lift probes need. Whether size_16m learns more per minute than
  the baseline or size_5m has not been measured: that is the window's first question.
  Carried memory state, the setter instructing through the episode and smoothed move / look
  bins are those of scripts/gpu_act.sh; `steps` (the cosine's length) is the estimate above.
  """
  _scale(c, (24, 48, 96, 192), 256, 8, (512, 512), 384, 192, 2, (256,), (256,))  # size_16m
  c.train.update(steps=12_000,
                 batch_size=64,
                 unroll=16,
                 warmup=500,
                 carry_state=True,
                 ckpt_every=2_000,
                 keep=6,
                 log_every=100,
                 val_every=2_000,
                 val_batches=4)
  c.loss.bin_sigma = 1.5
  c.env = env_config.tiny_config()
  c.env.instr_per_episode = 40
  c.data.update(source='stream', episodes=2_000, val_episodes=50)
  c.eval.update(episodes=100, batch_size=100, videos=2, curve_episodes=32)
