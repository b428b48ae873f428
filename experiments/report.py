"""Report of one run (or a comparison of several): plots + a markdown page.

  python -m experiments.report --workdir runs/tiny
  python -m experiments.report --compare runs/size_5m runs/size_16m --out runs/scaling

One run: loss curves (train and validation per loss, as the paper's Figure 3A), the probe bar
chart with 95% intervals beside the expert and a random policy (Figure 3C), where the episodes fail
(each probe's phases, `playhouse_mjx.phases`, agent beside expert and random), the videos the
evaluation wrote, and a table of everything, in `WORKDIR/report/report.md`. Several runs: probe
success against parameter count and against data fraction (Figure 4) and a table.
"""
from __future__ import annotations

import json
import math
import os
import sys

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402

from experiments.common import read_jsonl  # noqa: E402

# playhouse_mjx.phases.ORDER, repeated so that reports need no JAX import
PHASE_ORDER = ('min_dist', 'end_within_reach', 'reach', 'aimed', 'grabbed', 'lifted', 'released',
               'aim_steps', 'aim_frames', 'longest_hold')
STEP_PHASES = PHASE_ORDER[-3:]  # the counts of env steps (phases.STEP_COUNTS)


def _phase_cell(name: str, v: float) -> str:
  if name in STEP_PHASES:
    return f'{v:.1f} steps'
  return f'{v:.2f} m' if name == 'min_dist' else f'{v:.0%}'


def read_metrics(workdir: str) -> list[dict]:
  """metrics.jsonl without the rows a resume superseded (see `latest_rows`)."""
  return latest_rows(read_jsonl(os.path.join(workdir, 'metrics.jsonl')))


def latest_rows(rows: list[dict]) -> list[dict]:
  """The rows of the run as it went on: a run stopped past its last checkpoint and resumed from
  it logs the steps after the checkpoint again, so a row whose step is below an earlier row's
  drops the earlier rows from that step on (the trajectory the resume threw away)."""
  kept: list[dict] = []
  last = -1
  for row in rows:
    if 'step' in row:
      if row['step'] < last:
        kept = [r for r in kept if r.get('step', -1) < row['step']]
      last = row['step']
    kept.append(row)
  return kept


def read_eval(workdir: str) -> dict:
  path = os.path.join(workdir, 'eval', 'results.json')
  if not os.path.exists(path):
    return {}
  with open(path) as f:
    return json.load(f)


def _series(rows, key):
  xs, ys = [], []
  for r in rows:
    v = r.get(key)
    if isinstance(v, (int, float)) and math.isfinite(v):
      xs.append(r.get('step', len(xs)))
      ys.append(v)
  return xs, ys


def _train_loss_keys(rows):
  """Loss keys of the training rows: `loss/...` as the trainer logs them (or `train/loss...`)."""
  return sorted({
      k for r in rows for k in r
      if (k.startswith('loss/') or k.startswith('train/')) and 'loss' in k
  })


def plot_losses(rows: list[dict], path: str) -> list[str]:
  """Train (and validation, logged as `val/<key>`) curves of every loss, one panel each."""
  keys = _train_loss_keys(rows)
  if not keys:
    return []
  n = len(keys)
  cols = min(4, n)
  rws = math.ceil(n / cols)
  fig, axes = plt.subplots(rws, cols, figsize=(3.4 * cols, 2.6 * rws), squeeze=False)
  for ax, k in zip(axes.flat, keys):
    name = k.removeprefix('train/')
    ax.plot(*_series(rows, k), label='train', lw=1)
    vx, vy = _series(rows, 'val/' + name)
    if vx:
      ax.plot(vx, vy, 'o-', label='validation', lw=1, ms=3)
    ax.set_title(name, fontsize=9)
    ax.set_xlabel('step', fontsize=8)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=7)
  for ax in list(axes.flat)[n:]:
    ax.axis('off')
  fig.tight_layout()
  fig.savefig(path, dpi=110)
  plt.close(fig)
  return keys


def plot_probes(results: dict, path: str):
  """Per-probe success with 95% intervals: agent beside expert and random (Figure 3C)."""
  policies = [p for p in ('agent', 'expert', 'random') if p in results]
  if not policies:
    return
  probes = list(results[policies[0]].keys())
  width = 0.8 / len(policies)
  fig, ax = plt.subplots(figsize=(1.2 + 1.1 * len(probes), 3.2))
  colours = {'agent': '#3366cc', 'expert': '#999999', 'random': '#dd8844'}
  for i, pol in enumerate(policies):
    xs, ys, lo, hi = [], [], [], []
    for j, probe in enumerate(probes):
      r = results[pol].get(probe)
      if r is None:
        continue
      xs.append(j + (i - (len(policies) - 1) / 2) * width)
      ys.append(r['success'])
      lo.append(max(0.0, r['success'] - r['ci95'][0]))  # results written before wilson's
      hi.append(max(0.0, r['ci95'][1] - r['success']))  # clamp can be off by one rounding
    ax.bar(xs, ys, width, yerr=[lo, hi], capsize=2, label=pol, color=colours[pol])
  ax.set_xticks(range(len(probes)))
  ax.set_xticklabels(probes)
  ax.set_ylim(0, 1.05)
  ax.set_ylabel('success rate')
  ax.legend(fontsize=8)
  fig.tight_layout()
  fig.savefig(path, dpi=110)
  plt.close(fig)


HEADS = ('move_noop', 'move', 'look', 'rotate', 'push_pull', 'grab', 'text_noop', 'text', 'cr')


def accuracy_table(rows: list[dict]) -> list[str]:
  """Markdown lines: each head's last validation (else training) accuracy beside its base rate,
  the accuracy of always predicting the most common value on the same batches."""
  for prefix in ('val/', ''):
    last = next((r for r in reversed(rows) if f'{prefix}acc/move' in r), None)
    if last is not None:
      break
  if last is None:
    return []
  where = 'validation' if prefix else 'training'
  out = [
      f'## Accuracy per head ({where}, step {last.get("step")})', '',
      'Base rate: always predicting the most common value on the same batches (cr: 0.5).', '',
      '| head | accuracy | base rate | above base |', '|---|---|---|---|'
  ]
  for h in HEADS:
    acc = last.get(f'{prefix}acc/{h}')
    if acc is None:
      continue
    base = 0.5 if h == 'cr' else last.get(f'{prefix}base/{h}')
    b = '-' if base is None else f'{base:.3f}'
    above = '-' if base is None else f'{acc - base:+.3f}'
    out.append(f'| {h} | {acc:.3f} | {b} | {above} |')
  return out + ['']


def _fmt(r):
  return f"{r['success']:.2f} [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}] (n={r['n']})"


def phase_table(results: dict) -> list[str]:
  """Markdown lines: each probe's phases (`playhouse_mjx.phases`, in `evaluate`'s results as
  'phases') with one column per policy of `results` ({policy: {probe: result}}); [] when no
  probe has any (results written before phases were)."""
  pols = list(results)
  rows = []
  for probe in results[pols[0]]:
    seen = [
        ph for ph in PHASE_ORDER
        if any(ph in results[p].get(probe, {}).get('phases', {}) for p in pols)
    ]
    for ph in seen:
      cells = []
      for p in pols:
        v = results[p].get(probe, {}).get('phases', {}).get(ph)
        cells.append('-' if v is None else _phase_cell(ph, v))
      rows.append(f'| {probe} | {ph} | ' + ' | '.join(cells) + ' |')
  if not rows:
    return []
  return [
      '## Where episodes fail (probe phases)', '',
      'Share of episodes that got the target within reach, aimed at it (the grab\'s pick), '
      'grabbed, lifted it above the judge\'s height and released it; min_dist: the closest the '
      'solver came (mean, m); end_within_reach: go episodes ending within the judge\'s distance; '
      'aim_steps: steps aimed at it with nothing held, aim_frames: those of them that end on a '
      'frame (the states the agent chooses from), longest_hold: the longest hold (means).', '',
      '| probe | phase | ' + ' | '.join(pols) + ' |', '|---' * (len(pols) + 2) + '|'
  ] + rows + ['']


def report_run(workdir: str) -> str:
  """Write WORKDIR/report/ and return the path of its report.md."""
  out = os.path.join(workdir, 'report')
  os.makedirs(out, exist_ok=True)
  rows = read_metrics(workdir)
  results = read_eval(workdir)
  lines = [f'# Report: {os.path.abspath(workdir)}', '']
  info_path = os.path.join(workdir, 'stages.json')
  if os.path.exists(info_path):
    with open(info_path) as f:
      stages = json.load(f)
    lines += ['## Stages', '', '| stage | info |', '|---|---|']
    for k, v in stages.items():
      lines.append(f'| {k} | ' + ', '.join(f'{a}={b}' for a, b in v.items()) + ' |')
    lines.append('')
  if rows:
    plot_losses(rows, os.path.join(out, 'losses.png'))
    last = rows[-1]
    lines += [
        '## Training', '', f'{len(rows)} log rows; last step {last.get("step")}.', '',
        '![losses](losses.png)', '', '| metric | last |', '|---|---|'
    ]
    for k in sorted(last):
      if isinstance(last[k], (int, float)):
        lines.append(f'| {k} | {last[k]:.4g} |')
    lines.append('')
  lines += accuracy_table(rows)
  info = results.get('info', {})
  results = {k: v for k, v in results.items() if k in ('agent', 'expert', 'random')}
  if results:
    plot_probes(results, os.path.join(out, 'probes.png'))
    pols = [p for p in ('agent', 'expert', 'random') if p in results]
    probes = list(results[pols[0]].keys())
    dec = (f"Agent decoding: {info['decoding']}" +
           (f", temperature {info['temperature']:g}" if info['decoding'] == 'sample' else '') +
           '.' if 'decoding' in info else
           'Agent decoding: not recorded (results written before it was).')
    lines += [
        '## Probe tasks (success, 95% Wilson interval)', '', dec, '', '![probes](probes.png)', '',
        '| probe | ' + ' | '.join(pols) + ' |', '|---' * (len(pols) + 1) + '|'
    ]
    for probe in probes:
      lines.append(f'| {probe} | ' + ' | '.join(
          _fmt(results[p][probe]) if probe in results[p] else '-' for p in pols) + ' |')
    if 'agent' in results and 'expert' in results:
      a = [results['agent'][p]['success'] for p in probes]
      e = [results['expert'][p]['success'] for p in probes]
      ratio = (sum(a) / len(a)) / max(sum(e) / len(e), 1e-9)
      lines += ['', f'Agent / expert success averaged over probes: {ratio:.3f}.']
    lines.append('')
    lines += phase_table({p: results[p] for p in pols})
  vids = os.path.join(workdir, 'videos')
  if os.path.isdir(vids):
    gifs = sorted(f for f in os.listdir(vids) if f.endswith('.gif'))
    if gifs:
      lines += ['## Videos', '']
      lines += [f'![{g}](../videos/{g})' for g in gifs]
      lines.append('')
  path = os.path.join(out, 'report.md')
  with open(path, 'w') as f:
    f.write('\n'.join(lines))
  return path


def _mean_success(results, policy='agent'):
  r = results.get(policy, {})
  return sum(v['success'] for v in r.values()) / len(r) if r else float('nan')


def report_compare(workdirs: list[str], out: str) -> str:
  """Scaling plots (Figure 4): mean probe success vs parameters and vs data fraction."""
  os.makedirs(out, exist_ok=True)
  pts = []
  for w in workdirs:
    res = read_eval(w)
    cfg_path = os.path.join(w, 'config.json')
    cfg = json.load(open(cfg_path)) if os.path.exists(cfg_path) else {}
    info = res.get('info', {})
    pts.append(
        dict(run=w,
             params=info.get('params'),
             fraction=cfg.get('data', {}).get('fraction'),
             success=_mean_success(res),
             loss=(read_metrics(w) or [{}])[-1].get('val/loss')))
  lines = [
      '# Comparison', '', '| run | params | data fraction | mean probe success | val loss |',
      '|---|---|---|---|---|'
  ]
  for p in pts:
    lines.append(
        f"| {p['run']} | {p['params']} | {p['fraction']} | {p['success']:.3f} | {p['loss']} |")
  fig, axes = plt.subplots(1, 2, figsize=(8, 3))
  for ax, key, label in ((axes[0], 'params', 'parameters'), (axes[1], 'fraction', 'data fraction')):
    xs = [(p[key], p['success']) for p in pts if p[key] is not None]
    if xs:
      xs.sort()
      ax.plot([x for x, _ in xs], [y for _, y in xs], 'o-')
      ax.set_xscale('log')
    ax.set_xlabel(label)
    ax.set_ylabel('mean probe success')
  fig.tight_layout()
  fig.savefig(os.path.join(out, 'scaling.png'), dpi=110)
  plt.close(fig)
  lines += ['', '![scaling](scaling.png)', '']
  path = os.path.join(out, 'report.md')
  with open(path, 'w') as f:
    f.write('\n'.join(lines))
  return path


def main(argv=None):
  import argparse
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
  p.add_argument('--workdir', help='one run to report')
  p.add_argument('--compare', nargs='+', help='several runs to compare (scaling plots)')
  p.add_argument('--out', help='output folder for --compare')
  a = p.parse_args(argv)
  if a.compare:
    if not a.out:
      p.error('--compare needs --out DIR')
    print(report_compare(a.compare, a.out))
  elif a.workdir:
    if not os.path.isdir(a.workdir):
      p.error(f'--workdir {a.workdir} does not exist')
    print(report_run(a.workdir))
  else:
    p.error('give --workdir DIR or --compare DIR... --out DIR')


if __name__ == '__main__':
  sys.exit(main())
