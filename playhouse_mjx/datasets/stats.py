"""The dataset statistics table (the paper's Table 1) from per-episode summaries.

`episode_summary(metadata)` keeps the few numbers per episode the table needs (so a resumed run
never has to read shards back); `table(summaries)` aggregates them; `to_markdown` formats it.
"""
from __future__ import annotations

import numpy as np

from playhouse_mjx import specs
from playhouse_mjx.datasets import text as text_lib


def _s(x) -> str:
  return x.decode() if isinstance(x, bytes) else str(x)


def episode_summary(meta: dict) -> dict:
  """JSON-able numbers of one episode, from its `episode_metadata`."""
  cut = meta.get('instr_cut', np.zeros(len(meta['instr_steps']), bool))
  return {
      'num_steps': int(meta['num_steps']),
      'idle_steps': int(meta['idle_steps']),
      'n_instr': len(meta['instr_steps']),
      'instr_steps': [int(x) for x, c in zip(meta['instr_steps'], cut) if not c],  # finished ones
      'prompts': [_s(p) for p in meta['prompts']],
      'setter': [_s(u) for u in meta['setter_utterances']],
      'solver_len': [text_lib.num_words(_s(u)) for u in meta['solver_utterances']],
      'has_drum': bool(meta['has_drum']),
  }


def _dist(x) -> dict:
  x = np.asarray(x, np.float64)
  if x.size == 0:
    return {'mean': float('nan'), 'std': float('nan'), 'p25': float('nan'), 'p75': float('nan')}
  return {
      'mean': float(x.mean()),
      'std': float(x.std()),
      'p25': float(np.percentile(x, 25)),
      'p75': float(np.percentile(x, 75))
  }


def table(summaries: list[dict], dropped: int = 0, num_bytes: int = 0) -> dict:
  """Aggregate episode summaries into the Table-1 numbers (plus size on disk per hour)."""
  steps = sum(s['num_steps'] for s in summaries)
  hours = steps / specs.STEP_HZ / 3600.0
  setter = [u for s in summaries for u in s['setter']]
  prompts = {}
  for s in summaries:
    for p in s['prompts']:
      prompts[p] = prompts.get(p, 0) + 1
  return {
      'episodes':
          len(summaries),
      'dropped_episodes':
          int(dropped),
      'hours':
          hours,
      'env_steps':
          int(steps),
      'mean_episode_minutes':
          steps / max(len(summaries), 1) / specs.STEP_HZ / 60.0,
      'unique_setter_utterances':
          len(set(setter)),
      'episodes_with_drum':
          sum(s['has_drum'] for s in summaries),
      'prompt_counts':
          dict(sorted(prompts.items())),
      'bytes':
          int(num_bytes),
      'mb_per_hour':
          num_bytes / 1e6 / hours if hours > 0 else float('nan'),
      'interaction_seconds_per_instruction':
          _dist([t / specs.STEP_HZ for s in summaries for t in s['instr_steps']]),
      'setter_utterance_length':
          _dist([text_lib.num_words(u) for u in setter]),
      'solver_utterance_length':
          _dist([n for s in summaries for n in s['solver_len']]),
      'instructions_per_episode':
          _dist([s['n_instr'] for s in summaries]),
      'idling_proportion':
          _dist([s['idle_steps'] / max(s['num_steps'], 1) for s in summaries]),
  }


_ROWS = (('Interaction time per instruction (seconds)', 'interaction_seconds_per_instruction'),
         ('Setter utterance length (words)', 'setter_utterance_length'),
         ('Solver utterance length (words)', 'solver_utterance_length'),
         ('Number of setter instructions per episode',
          'instructions_per_episode'), ('Idling proportion', 'idling_proportion'))


def to_markdown(t: dict) -> str:
  lines = [
      '| | Totals |', '|---|---|', f"| Number of episodes | {t['episodes']} |",
      f"| Episodes dropped (expert failed) | {t['dropped_episodes']} |",
      f"| Mean episode length (minutes) | {t['mean_episode_minutes']:.2f} |",
      f"| Total play time (hours) | {t['hours']:.3f} |",
      f"| Number of unique setter utterances | {t['unique_setter_utterances']} |",
      f"| Size on disk (MB per hour of play) | {t['mb_per_hour']:.1f} |", '',
      '| | Mean | Std | 25th | 75th |', '|---|---|---|---|---|'
  ]
  for name, key in _ROWS:
    d = t[key]
    lines.append(f"| {name} | {d['mean']:.2f} | {d['std']:.2f} | {d['p25']:.2f} | {d['p75']:.2f} |")
  return '\n'.join(lines) + '\n'
