"""Stage 3: score the trained agent on the probe tasks, beside the expert and a random policy.

  python -m experiments.evaluate --workdir runs/tiny

Loads the latest checkpoint of WORKDIR, runs `eval.episodes` episodes of each of `eval.probes`
(vmapped batches of `eval.batch_size`) for the agent, the scripted expert and a random policy,
writes WORKDIR/eval/results.json (all policies) and WORKDIR/eval/POLICY/results.{md,csv,png} and GIFs of one agent and one
expert episode per probe (the first `eval.videos` probes) under WORKDIR/videos. Each probe's result
holds its phases too (`playhouse_mjx.phases`: how far the episodes got; `experiments.report` puts
them side by side).
With several processes (--coordinator ...) the episodes are split over them and process 0
writes everything.

`--decoding greedy|sample` scores the same checkpoint with the other decoding than the run's
`eval.decoding` without touching its config: results then go to WORKDIR/eval_DECODING and the
GIFs get a `_DECODING` suffix, so both evaluations of one run sit side by side. `--seed N` does
the same for other episodes (WORKDIR/eval_seedN). A published run (experiments/results/NAME, with
its `params.msgpack`) scores again from a copy of its folder, without retraining:

  cp -r experiments/results/NAME runs/NAME && python -m experiments.evaluate --workdir runs/NAME --seed 7
"""
from __future__ import annotations

import json
import os

import jax
import numpy as np

from experiments import common


def _checkpointer(cfg, workdir: str):
  from mia_jax.checkpoint import Checkpointer
  ckpt = Checkpointer(os.path.join(workdir, 'ckpt'), 1, cfg.train.keep, use_async=False)
  if ckpt.latest_step() is None:
    ckpt.close()
    raise common.UsageError(f'error: no checkpoint in {workdir}/ckpt; train first '
                            f'(python -m experiments.train --workdir {workdir})')
  return ckpt


def checkpoint_steps(cfg, workdir: str) -> list[int]:
  """The steps of the checkpoints kept in WORKDIR/ckpt, ascending."""
  ckpt = _checkpointer(cfg, workdir)
  steps = sorted(int(s) for s in ckpt.all_steps())
  ckpt.close()
  return steps


PARAMS_FILE = 'params.msgpack'  # a published run's final parameters (experiments.publish)


def _template(cfg):
  """The train state's shapes and dtypes on one device (no initialiser runs: creating a real
  state is a ~50-s compile on a 2-core CPU for the tiny agent, only to be overwritten)."""
  from mia_jax.train_step import create_train_state
  dev = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
  return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=dev),
                      jax.eval_shape(lambda k: create_train_state(cfg, k), jax.random.key(0)))


def save_published_params(params, step: int, path: str) -> None:
  """Parameters only (flax msgpack, a few MB for the CPU agents) and their step, for
  `load_params` of a published run's folder (no optimizer state, no checkpoint manager)."""
  from flax import serialization
  with open(path, 'wb') as f:
    f.write(serialization.to_bytes({'params': jax.device_get(params), 'step': int(step)}))


def load_published_params(cfg, path: str):
  """-> (params, step) from `save_published_params`' file, checked against `cfg`'s model."""
  from flax import serialization
  want = {
      'params': jax.tree.map(lambda x: np.zeros(x.shape, x.dtype),
                             _template(cfg).params),
      'step': 0
  }
  with open(path, 'rb') as f:
    try:
      out = serialization.from_bytes(want, f.read())
    except (ValueError, KeyError) as e:
      raise common.UsageError(f'error: {path} does not hold parameters of this config\'s model '
                              f'({cfg.variant}): {str(e)[:200]}') from None
  bad = [
      k
      for k, (a,
              b) in enumerate(zip(jax.tree.leaves(want['params']), jax.tree.leaves(out['params'])))
      if np.shape(a) != np.shape(b)
  ]
  if bad:
    raise common.UsageError(
        f'error: {path}: {len(bad)} parameter arrays differ in shape from the '
        f'config\'s model ({cfg.variant}); was it published from another config?')
  return out['params'], int(out['step'])


def load_params(cfg, workdir: str, step: int | None = None):
  """-> (params, step) of the checkpoint at `step` (default: the latest); a folder without
  checkpoints but with a published run's `params.msgpack` (experiments.publish) gives those."""
  published = os.path.join(workdir, PARAMS_FILE)
  if step is None and not os.path.isdir(os.path.join(workdir,
                                                     'ckpt')) and os.path.exists(published):
    return load_published_params(cfg, published)
  template = _template(cfg)
  ckpt = _checkpointer(cfg, workdir)
  state, meta = ckpt.restore(template, step)
  ckpt.close()
  return state.params, int(meta['step'])


def decoding(e) -> tuple[bool | tuple[str, ...], float]:
  """(greedy, temperature) of `eval.decoding` ('sample' or 'greedy'), `eval.greedy_heads` (heads
  that take the argmax under 'sample') and `eval.temperature`; `greedy` as the actor takes it."""
  from mia_jax.heads import GREEDY_HEADS
  if e.decoding not in ('sample', 'greedy'):
    raise ValueError(f"eval.decoding={e.decoding!r}; valid: 'sample' (softmax(logits / "
                     "eval.temperature)) or 'greedy' (argmax)")
  if not e.temperature > 0:
    raise ValueError(f'eval.temperature={e.temperature} must be > 0')
  bad = [h for h in e.greedy_heads if h not in GREEDY_HEADS]
  if bad or isinstance(e.greedy_heads, str):
    raise ValueError(f'eval.greedy_heads={e.greedy_heads!r}: expected a tuple of head names from '
                     f'{", ".join(GREEDY_HEADS)}, e.g. "(\'grab\',)"')
  if e.decoding == 'greedy':
    return True, float(e.temperature)
  return tuple(e.greedy_heads) or False, float(e.temperature)


def agent_policy(cfg, params):
  """The trained agent as an evaluation policy, decoding as `eval.decoding` says."""
  import mia_jax
  from playhouse_mjx import evaluate as ev
  init_carry, act = mia_jax.make_actor(cfg)
  greedy, temp = decoding(cfg.eval)
  batched = jax.vmap(lambda p, c, o, k: act(p, c, o, k, greedy, temp), in_axes=(None, 0, 0, 0))

  def act_fn(p, carry, obs, key):
    return batched(p, carry, obs, jax.random.split(key, obs['text'].shape[0]))

  return ev.agent_policy(act_fn, params, init_carry)


def learning_curve(cfg,
                   workdir: str,
                   key,
                   ecfg,
                   known: dict | None = None,
                   path: str | None = None) -> list[dict]:
  """Agent success per probe at every kept checkpoint: probe success against data seen.

  `known` maps steps already scored (the main evaluation) to their results, to skip them;
  `path` gets the rows so far after each checkpoint (a killed run keeps what it scored).
  `eval.curve_episodes` (default `eval.episodes`) episodes per probe at each earlier checkpoint.
  """
  from playhouse_mjx import evaluate as ev
  from playhouse_mjx import specs
  e, rows = cfg.eval, []
  policy, cache = agent_policy(cfg, None), {}  # every checkpoint reuses one compile
  frames_per_step = cfg.train.batch_size * cfg.train.unroll * specs.MACRO
  for step in checkpoint_steps(cfg, workdir):
    res, n = (known or {}).get(step), int(e.episodes)
    if res is None:
      params, _ = load_params(cfg, workdir, step)
      print(f'learning curve: agent at step {step}')
      n = int(e.curve_episodes or e.episodes)
      res = ev.evaluate(policy.bind(params),
                        tuple(e.probes),
                        n,
                        key,
                        min(int(e.batch_size), n),
                        ecfg,
                        cache=cache,
                        compiler_options=ev.cpu_compiler_options(cfg.xla_cpu_opt_level))
    frames = step * frames_per_step
    rows.append({
        'step': step,
        'frames': frames,
        'hours': frames / specs.STEP_HZ / 3600,
        'episodes': n,
        'mean': sum(r['success'] for r in res.values()) / len(res),
        'probes': {
            p: r['success'] for p, r in res.items()
        }
    })
    if path:
      with open(path, 'w') as f:
        json.dump(rows, f, indent=2)
  return rows


def run(cfg,
        workdir: str,
        baselines: bool = True,
        curve: bool = False,
        decoding_override: str | None = None,
        seed_override: int | None = None,
        greedy_heads_override: list[str] | None = None) -> dict:
  import mia_jax
  from playhouse_mjx import evaluate as ev
  from experiments import videos
  suffix = ''
  if decoding_override and decoding_override != cfg.eval.decoding:
    cfg = cfg.copy_and_resolve_references()
    cfg.eval.decoding = decoding_override
    decoding(cfg.eval)  # a bad name fails here, before any work
    suffix = f'_{decoding_override}'
  if seed_override is not None and seed_override != cfg.eval.seed:
    cfg = cfg.copy_and_resolve_references()
    cfg.eval.seed = int(seed_override)
    suffix += f'_seed{seed_override}'
  if greedy_heads_override is not None and tuple(greedy_heads_override) != tuple(
      cfg.eval.greedy_heads):
    cfg = cfg.copy_and_resolve_references()
    cfg.eval.greedy_heads = tuple(greedy_heads_override)
    try:
      decoding(cfg.eval)  # a bad head name fails here, before any work
    except ValueError as err:
      raise common.UsageError(f'error: --greedy_heads: {err}') from None
    suffix += '_greedy-' + ('-'.join(greedy_heads_override) or 'none')
  if curve and suffix:
    raise common.UsageError(
        'error: --curve scores the run with its own eval.decoding, eval.seed and '
        'eval.greedy_heads; drop --decoding / --seed / --greedy_heads or --curve')
  e = cfg.eval
  out = os.path.join(workdir, 'eval' + suffix)
  os.makedirs(out, exist_ok=True)
  params, step = load_params(cfg, workdir)
  ecfg = common.playhouse_config(cfg)
  key = jax.random.key(int(e.seed))
  probes = tuple(e.probes)
  results = {}
  policies = {'agent': agent_policy(cfg, params)}
  if baselines:
    policies['expert'] = ev.expert_policy()
    policies['random'] = ev.random_policy()
  main = common.is_main()  # every process has the gathered results; one writes them
  filmed = probes[:int(e.videos)] if main else ()
  cache, paths = {}, {}  # envs and resets shared by the policies; episodes for the GIFs
  options = ev.cpu_compiler_options(cfg.xla_cpu_opt_level)
  for name, pol in policies.items():
    print(f'evaluating {name} on {", ".join(probes)} ({e.episodes} episodes each)')
    paths[name] = {}
    results[name] = ev.evaluate(pol,
                                probes,
                                e.episodes,
                                key,
                                e.batch_size,
                                ecfg,
                                cache=cache,
                                trajectories=paths[name],
                                record=filmed if name in ('agent', 'expert') else (),
                                compiler_options=options)
  results['info'] = {
      'step': step,
      'params': int(mia_jax.count_parameters(cfg)),
      'variant': cfg.variant,
      'episodes': int(e.episodes),
      'decoding': e.decoding,
      'temperature': float(e.temperature),
      'greedy_heads': list(e.greedy_heads),
      'device': str(jax.devices()[0].device_kind)
  }
  results['info']['processes'] = jax.process_count()
  for name in policies if main else ():  # per-policy csv/md/png tables
    ev.write_report(results[name],
                    os.path.join(out, name),
                    title=f'{name} ({cfg.variant}, step {step})')
  if main:
    with open(os.path.join(out, 'results.json'), 'w') as f:
      json.dump(results, f, indent=2)
  vids, gif_cache = [], {}
  for probe in filmed:  # the first scored episode of each filmed probe
    for name in ('agent', 'expert'):
      if probe in paths.get(name, {}):
        vids.append(
            videos.write_gif(paths[name][probe], probe, ecfg,
                             os.path.join(workdir, 'videos', f'{name}_{probe}{suffix}.gif'),
                             gif_cache, options))
  if curve:  # last, so a slow curve never costs the main results or the videos
    learning_curve(cfg, workdir, key, ecfg, {step: results['agent']},
                   os.path.join(out, 'curve.json') if main else None)
  return {
      'step': step,
      'mean_agent': sum(r['success'] for r in results['agent'].values()) / len(probes),
      'videos': len(vids)
  }


if __name__ == '__main__':
  from absl import flags
  flags.DEFINE_bool(
      'curve', False, 'Also score the agent at every kept checkpoint '
      '(WORKDIR/eval/curve.json: probe success against frames seen).')
  flags.DEFINE_bool('baselines', True, 'Also score the expert and a random policy.')
  flags.DEFINE_enum(
      'decoding', None, ['sample', 'greedy'], 'Score with this decoding instead of the run\'s '
      'eval.decoding (results in WORKDIR/eval_DECODING; the config is not changed).')
  flags.DEFINE_integer(
      'seed', None, 'Score on other episodes: this eval.seed instead of the run\'s (results in '
      'WORKDIR/eval_seedN; the config is not changed).')
  flags.DEFINE_list(
      'greedy_heads', None, 'Under sample decoding, take the argmax of these heads instead of '
      'the run\'s eval.greedy_heads, e.g. grab (results in WORKDIR/eval_greedy-grab; the config '
      'is not changed).')
  common.launch(
      run, {
          'curve': 'curve',
          'baselines': 'baselines',
          'decoding_override': 'decoding',
          'seed_override': 'seed',
          'greedy_heads_override': 'greedy_heads'
      })
