"""Copy a finished run (or a set of ablation runs) into `experiments/results/NAME/`, for committing.

  python -m experiments.publish --workdir runs/gpu --name gpu_baseline
  python -m experiments.publish --ablation baseline=runs/gpu no_cr=runs/gpu_no_cr \
      flat=runs/gpu_flat --name gpu_ablations

One run: `summary.json` (device, variant, parameters, steps, frames and hours of play seen,
training wall time, probe success of agent / expert / random), `README.md` with the table, the
loss curves, the probe bar chart, the learning curve if `evaluate --curve` wrote one, the config,
the metrics, up to three GIFs and the evaluated step's parameters (`params.msgpack`, parameters
only: 5 MB for the 1.2 M `cpu` agent), so that a copy of the folder scores again with
`python -m experiments.evaluate --workdir COPY --seed N`. Several runs: a table and a chart of each
variant's mean probe success and its drop against the baseline (the paper's Figure 3B). Everything
small enough to commit; checkpoints are never copied.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402

from experiments import common, report  # noqa: E402

STEP_HZ, MACRO = 15, 8  # playhouse_mjx.specs; repeated here so the tables need no JAX import
POLICIES = ('agent', 'expert', 'random')


def _house(cfg: dict) -> str | None:
  """The run's house: the preset its `env` tree matches ('tiny', 'default' or 'custom'); runs
  from before the tree recorded the name as `data.env`."""
  if isinstance(cfg.get('env'), dict):
    from playhouse_mjx import config as config_lib  # pylint: disable=g-import-not-at-top
    return config_lib.house_name(cfg['env'])
  return cfg.get('data', {}).get('env')


def _load(path, default=None):
  if not os.path.exists(path):
    return default
  with open(path) as f:
    return json.load(f)


# What makes two runs' probe episodes the same ones: the house, the probes, how many, the seed.
SAME_EPISODES = (('env',), ('eval', 'probes'), ('eval', 'episodes'), ('eval', 'seed'),
                 ('eval', 'batch_size'))


def baselines_of(cfg: dict, other: str) -> dict:
  """{'expert': ..., 'random': ...} of the evaluated run (a workdir, or a published folder) `other`,
  for a run evaluated with `--nobaselines` on the same probe episodes (SAME_EPISODES, checked)."""
  res = _load(os.path.join(other, 'eval', 'results.json')) or _load(os.path.join(
      other, 'eval.json'))
  ocfg = _load(os.path.join(other, 'config.json'))
  if not res or not ocfg:
    raise common.UsageError(f'error: --baselines_from {other}: no eval/results.json (or eval.json) '
                            'and config.json there; give an evaluated run or a published folder')
  for path in SAME_EPISODES:
    mine, theirs = cfg, ocfg
    for k in path:
      mine, theirs = (mine or {}).get(k), (theirs or {}).get(k)
    if mine != theirs:
      raise common.UsageError(
          f'error: --baselines_from {other}: its {".".join(path)} differs from this run\'s, so its '
          'expert and random policy played other episodes; evaluate this run with baselines')
  missing = [p for p in ('expert', 'random') if p not in res]
  if missing:
    raise common.UsageError(f'error: --baselines_from {other} has no {" / ".join(missing)} rows')
  return {p: res[p] for p in ('expert', 'random')}


def summarize(workdir: str, baselines_from: str | None = None) -> dict:
  """What a reader needs to know about one run, from its files (config, metrics, eval);
  `baselines_from`: the expert and random rows of another run on the same episodes."""
  cfg = _load(os.path.join(workdir, 'config.json'), {})
  rows = report.read_metrics(workdir)
  res = report.read_eval(workdir)
  if not res:
    raise common.UsageError(f'error: {workdir}/eval/results.json not found; run '
                            f'`python -m experiments.evaluate --workdir {workdir}` first')
  if baselines_from:
    res = {**baselines_of(cfg, baselines_from), **res}
  info = res.get('info', {})
  t = cfg.get('train', {})
  step = int(info.get('step', rows[-1]['step'] if rows else 0))
  frames = step * int(t.get('batch_size', 0)) * int(t.get('unroll', 0)) * MACRO
  walls = [r['wall_s'] for r in rows if 'wall_s' in r and r.get('step', 0) <= step]
  out = {
      'workdir': os.path.abspath(workdir),
      'variant': cfg.get('variant'),
      'device': info.get('device'),
      'params': info.get('params'),
      'step': step,
      'frames': frames,
      'observations': frames // MACRO,
      'hours_of_play': frames / STEP_HZ / 3600,
      'train_wall_s': walls[-1] if walls else None,
      'data_source': cfg.get('data', {}).get('source'),
      'env': _house(cfg),
      'eval_episodes': info.get('episodes'),
      'baselines_from': baselines_from,
      'probes': {}
  }
  for pol in POLICIES:
    if pol in res:
      out['probes'][pol] = res[pol]
      out[f'mean_{pol}'] = sum(r['success'] for r in res[pol].values()) / len(res[pol])
  if 'mean_agent' in out and out.get('mean_expert'):
    out['agent_over_expert'] = out['mean_agent'] / out['mean_expert']
  if 'agent' in res and 'random' in res:
    out['probes_above_random'] = sum(  # the two 95 % intervals apart, not just the point
        res['agent'][p]['ci95'][0] > res['random'][p]['ci95'][1] for p in res['agent'])
  out['decoding'] = info.get('decoding')
  out['greedy_heads'] = info.get('greedy_heads', [])  # under 'sample': heads taking the argmax
  # `evaluate --decoding X` (WORKDIR/eval_X) or `--greedy_heads H` (eval_greedy-H) of the same
  # checkpoint; other seeds (eval_seedN) are other episodes, not other decodings.
  out['other_decodings'] = {}
  others = sorted(d[len('eval_'):]
                  for d in os.listdir(workdir)
                  if d.startswith('eval_') and 'seed' not in d) if os.path.isdir(workdir) else []
  for dec in others:
    other = _load(os.path.join(workdir, f'eval_{dec}', 'results.json'))
    if dec != out['decoding'] and other and other.get('info', {}).get('step') == step:
      out['other_decodings'][dec] = other['agent']
  return out


def _with_final_point(curve: list[dict], s: dict) -> list[dict]:
  """The curve plus the main evaluation's checkpoint when a cut-short `evaluate --curve` did
  not reach it (the curve scores the kept checkpoints in ascending order; the last is s['step'])."""
  if 'agent' not in s['probes'] or any(c['step'] == s['step'] for c in curve):
    return curve
  agent = s['probes']['agent']
  return curve + [{
      'step': s['step'],
      'frames': s['frames'],
      'hours': s['hours_of_play'],
      'episodes': s['eval_episodes'],
      'mean': s['mean_agent'],
      'probes': {
          p: r['success'] for p, r in agent.items()
      }
  }]


def train_curve(rows: list[dict], cfg: dict) -> list[dict]:
  """The in-training probe scores of metrics.jsonl (`probe/<name>`, train.probe_every) as curve
  rows (the form of `evaluate --curve`'s curve.json); the phases (`probe/<name>/<phase>`) are
  left out."""
  from playhouse_mjx import specs  # pylint: disable=g-import-not-at-top
  out = []
  for r in rows:
    probes = {  # probe/<name>/<phase> (the phases) are not success rates
        k[len('probe/'):]: v
        for k, v in r.items()
        if k.startswith('probe/') and k != 'probe/mean' and k.count('/') == 1
    }
    if probes:
      t = cfg['train']
      frames = r['step'] * t['batch_size'] * t['unroll'] * specs.MACRO
      out.append({
          'step': r['step'],
          'frames': frames,
          'hours': frames / specs.STEP_HZ / 3600,
          'episodes': t['probe_episodes'],
          'mean': sum(probes.values()) / len(probes),
          'probes': probes
      })
  return out


def plot_curve(curve: list[dict],
               path: str,
               expert: dict | None = None,
               random: dict | None = None):
  """Probe success of the agent at each checkpoint against hours of play seen (with the expert's
  and the random policy's mean over the same probes as lines, where given)."""
  fig, ax = plt.subplots(figsize=(5.5, 3.2))
  xs = [c['hours'] for c in curve]
  for probe in curve[0]['probes']:
    ax.plot(xs, [c['probes'][probe] for c in curve], 'o-', lw=1, ms=3, label=probe)
  ax.plot(xs, [c['mean'] for c in curve], 'k-', lw=2.5, label='mean')
  shown = list(curve[0]['probes'])
  for pol, ls in ((expert, '--'), (random, ':')):
    vals = [pol[p]['success'] for p in shown if p in (pol or {})]
    if vals:
      ax.axhline(sum(vals) / len(vals),
                 color='grey',
                 ls=ls,
                 label=f'{"expert" if pol is expert else "random"} mean')
  ax.set_xlabel('hours of play seen')
  ax.set_ylabel('success rate')
  ax.set_ylim(0, 1.05)
  ax.legend(fontsize=7, ncol=2)
  fig.tight_layout()
  fig.savefig(path, dpi=110)
  plt.close(fig)


def _fmt(r):
  return f"{r['success']:.2f} [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}]"


def _copy_run_files(workdir: str, out: str, s: dict):
  """config, metrics, evaluation results and the evaluated parameters (to score again)."""
  for name in ('config.json', 'metrics.jsonl'):
    if os.path.exists(os.path.join(workdir, name)):
      shutil.copy(os.path.join(workdir, name), os.path.join(out, name))
  shutil.copy(os.path.join(workdir, 'eval', 'results.json'), os.path.join(out, 'eval.json'))
  if os.path.isdir(os.path.join(workdir, 'ckpt')):
    from experiments import evaluate as ev_run  # pylint: disable=g-import-not-at-top
    params, step = ev_run.load_params(common.resolve_config(None, workdir), workdir, s['step'])
    ev_run.save_published_params(params, step, os.path.join(out, ev_run.PARAMS_FILE))
  for dec in s['other_decodings']:
    shutil.copy(os.path.join(workdir, f'eval_{dec}', 'results.json'),
                os.path.join(out, f'eval_{dec}.json'))


def _run_figures(workdir: str, out: str, s: dict, rows: list) -> list[tuple[str, str]]:
  """Draws the run's figures into `out` -> [(title, file)]: probes, losses, learning curve and
  the in-training probe curve, those the run has data for."""
  figs = [('Probe success, 95% Wilson intervals', 'probes.png')]
  report.plot_probes({p: s['probes'][p] for p in s['probes']}, os.path.join(out, 'probes.png'))
  if rows and report.plot_losses(rows, os.path.join(out, 'losses.png')):
    figs.append(('Training and validation losses', 'losses.png'))
  lines = s['probes'].get('expert'), s['probes'].get('random')
  curve = _load(os.path.join(workdir, 'eval', 'curve.json'))
  if curve:
    curve = _with_final_point(curve, s)
    with open(os.path.join(out, 'curve.json'), 'w') as f:
      json.dump(curve, f, indent=2)
    plot_curve(curve, os.path.join(out, 'curve.png'), *lines)
    figs.append(('Learning curve: agent success against hours of play seen', 'curve.png'))
  cfg = _load(os.path.join(workdir, 'config.json'))
  during = train_curve(rows, cfg) if cfg else []
  if during:
    with open(os.path.join(out, 'train_curve.json'), 'w') as f:
      json.dump(during, f, indent=2)
    plot_curve(during, os.path.join(out, 'train_curve.png'), *lines)
    figs.append((f'During training (`train.probe_every`): agent success on the same '
                 f'{during[0]["episodes"]} episodes per probe at each point', 'train_curve.png'))
  return figs


def _copy_gifs(workdir: str, out: str, n: int = 3) -> list[str]:
  vids, gifs = os.path.join(workdir, 'videos'), []
  if os.path.isdir(vids):
    os.makedirs(os.path.join(out, 'videos'), exist_ok=True)
    for g in sorted(f for f in os.listdir(vids) if f.endswith('.gif'))[:n]:
      shutil.copy(os.path.join(vids, g), os.path.join(out, 'videos', g))
      gifs.append(g)
  return gifs


def _run_header(s: dict, command: str, baselines_from: str | None) -> list[str]:
  """The README's title and bullet list: parameters, data, training, evaluation, command."""
  wall = s['train_wall_s']
  lines = [
      f"# {s['variant']} on {s['device']}", '',
      f"- parameters: {s['params']:,}" if s['params'] else '- parameters: ?',
      f"- data: {s['data_source']} (env `{s['env']}`)",
      f"- training: {s['step']:,} steps, {s['frames']:,} frames "
      f"({s['observations']:,} observations), {s['hours_of_play']:.1f} hours of play seen, " +
      (f'{wall / 60:.1f} min of training wall time' if wall else 'wall time not logged'),
      f"- evaluation: {s['eval_episodes']} episodes per probe, agent decoding "
      f"`{s['decoding']}`" +
      (f" (argmax for {', '.join(s['greedy_heads'])})" if s['greedy_heads'] else '') +
      ''.join(f', and `{d}` (column "agent ({d})")' for d in s['other_decodings']) +
      (f"; expert and random policy: `{baselines_from}`'s, on the same episodes (house, probes, "
       'episodes and seed checked)' if baselines_from else '')
  ]
  if command:
    lines.append(f'- reproduce: `{command}`')
  return lines


def _probe_table(s: dict) -> tuple[list[str], dict, list[str]]:
  """The probe x policy table -> (lines, its columns, the probes)."""
  cols = {p: s['probes'][p] for p in POLICIES if p in s['probes']}
  if 'agent' in cols:  # the other decoding's column right after the agent's
    cols = dict([('agent', cols.pop('agent'))] +
                [(f'agent ({d})', r) for d, r in s['other_decodings'].items()] + list(cols.items()))
  # A question's base rate (playhouse_mjx.evaluate.answer_prior): always the one best answer.
  prior = {
      p: r['answer_prior'] for res in cols.values() for p, r in res.items() if 'answer_prior' in r
  }
  extra = ' always one answer |' if prior else ''
  lines = [
      '| probe | ' + ' | '.join(cols) + ' |' + extra, '|---' * (1 + len(cols) + bool(prior)) + '|'
  ]
  probes = list(s['probes'].get('agent', next(iter(s['probes'].values()))))
  for probe in probes:
    cell = (f" {prior[probe]['share']:.2f} ({prior[probe]['answer']}) |"
            if probe in prior else ' - |') if prior else ''
    lines.append(f'| {probe} | ' + ' | '.join(_fmt(r[probe]) for r in cols.values()) + ' |' + cell)
  lines.append('| **mean** | ' + ' | '.join(
      f"{sum(x['success'] for x in r.values()) / len(r):.3f}" for r in cols.values()) + ' |' +
               (' |' if prior else ''))
  return lines, cols, probes


def publish_run(workdir: str,
                out: str,
                command: str = '',
                baselines_from: str | None = None) -> dict:
  os.makedirs(out, exist_ok=True)
  s = summarize(workdir, baselines_from)
  rows = report.read_metrics(workdir)
  _copy_run_files(workdir, out, s)
  figs = _run_figures(workdir, out, s, rows)
  gifs = _copy_gifs(workdir, out)
  with open(os.path.join(out, 'summary.json'), 'w') as f:
    json.dump(s, f, indent=2)
  table, cols, probes = _probe_table(s)
  lines = _run_header(s, command, baselines_from) + [''] + table
  if 'agent_over_expert' in s:
    lines += [
        '', f"Agent / expert, averaged over probes: **{s['agent_over_expert']:.3f}** "
        f"(target 0.75). Probes where the agent's whole 95% interval lies above the random "
        f"policy's: {s.get('probes_above_random', '?')} / {len(probes)}."
    ]
  phase_lines = report.phase_table(cols)
  if phase_lines:
    lines += [''] + phase_lines[:-1]
  for title, fig in figs:
    lines += ['', f'## {title}', '', f'![{title}]({fig})']
  if gifs:
    lines += ['', '## Videos', ''] + [f'![{g}](videos/{g})' for g in gifs]
  with open(os.path.join(out, 'README.md'), 'w') as f:
    f.write('\n'.join(lines) + '\n')
  return s


def publish_ablation(runs: dict[str, str], out: str, command: str = '') -> list[dict]:
  """Figure 3B: mean probe success of each variant and its drop against `baseline`."""
  if 'baseline' not in runs:
    raise common.UsageError('error: --ablation needs a baseline=DIR entry to compare against')
  os.makedirs(out, exist_ok=True)
  sums = {k: summarize(w) for k, w in runs.items()}
  base = sums['baseline']['mean_agent']
  table = []
  for k, s in sums.items():
    table.append({
        'variant': k,
        'step': s['step'],
        'hours_of_play': s['hours_of_play'],
        'mean_agent': s['mean_agent'],
        'drop': base - s['mean_agent'],
        'relative_drop': (base - s['mean_agent']) / base if base > 0 else math.nan,
        'probes': {
            p: r['success'] for p, r in s['probes']['agent'].items()
        }
    })
  with open(os.path.join(out, 'ablations.json'), 'w') as f:
    json.dump(table, f, indent=2)
  others = [r for r in table if r['variant'] != 'baseline']
  fig, ax = plt.subplots(figsize=(1.5 + 1.0 * max(len(others), 1), 3.0))
  ax.bar([r['variant'] for r in others], [r['drop'] for r in others], color='#cc5544')
  ax.axhline(0, color='k', lw=0.8)
  ax.set_ylabel('drop in mean probe success\nagainst the baseline')
  fig.tight_layout()
  fig.savefig(os.path.join(out, 'ablations.png'), dpi=110)
  plt.close(fig)
  probes = list(table[0]['probes'])
  lines = [
      '# Ablations (Figure 3B)', '', f'Baseline mean probe success: {base:.3f}.', '',
      '| variant | steps | hours of play | ' + ' | '.join(probes) + ' | mean | drop vs baseline |',
      '|---' * (len(probes) + 5) + '|'
  ]
  for r in table:
    lines.append(f"| {r['variant']} | {r['step']:,} | {r['hours_of_play']:.1f} | " +
                 ' | '.join(f"{r['probes'][p]:.2f}" for p in probes) +
                 f" | {r['mean_agent']:.3f} | {r['drop']:+.3f} |")
  if command:
    lines += ['', f'Reproduce: `{command}`']
  lines += ['', '![ablations](ablations.png)']
  with open(os.path.join(out, 'README.md'), 'w') as f:
    f.write('\n'.join(lines) + '\n')
  return table


@common.usage_errors
def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
  p.add_argument('--workdir', help='one evaluated run to publish')
  p.add_argument('--ablation',
                 nargs='+',
                 metavar='VARIANT=DIR',
                 help='evaluated runs to compare; one must be baseline=DIR')
  p.add_argument('--name', required=True, help='folder name under --root')
  p.add_argument('--root', default='experiments/results')
  p.add_argument('--command', default='', help='the command that reproduces it (for the README)')
  p.add_argument('--baselines_from',
                 help='with --workdir evaluated --nobaselines: the expert and random rows of '
                 'this evaluated run (or published folder), whose probe episodes are the same')
  a = p.parse_args(argv)
  out = os.path.join(a.root, a.name)
  if a.ablation:
    runs = {}
    for item in a.ablation:
      if '=' not in item:
        p.error(f'--ablation entries are VARIANT=DIR, got {item!r}')
      k, w = item.split('=', 1)
      runs[k] = w
    publish_ablation(runs, out, a.command)
  elif a.workdir:
    if not os.path.isdir(a.workdir):
      p.error(f'--workdir {a.workdir} does not exist')
    publish_run(a.workdir, out, a.command, a.baselines_from)
  else:
    p.error('give --workdir DIR or --ablation baseline=DIR VARIANT=DIR ...')
  print(os.path.join(out, 'README.md'))


if __name__ == '__main__':
  sys.exit(main())
