"""The expert gate on a small sample: the real Playhouse, the real setter and judge, tiny config.

Every prompt type the config enables gets GAMES fresh games in ONE vmapped batch (one compile);
the expert must succeed, as scored by the game's judge, in >= 90% of the feasible games pooled
over all prompts, and in at least GAMES - 2 of each prompt's games.

Why 90% and not the 98% gate: with 8 games per prompt (88 games pooled) one unlucky house per
prompt is 12.5% of that prompt, and the full gate is measured by benchmarks/bench_expert_gate.py
over 1,000 games per prompt. The per-prompt floor (GAMES - 2) still fails if a whole prompt type
breaks. Compiling reset + setter + expert + physics dominates the runtime on CPU.
"""
import numpy as np

import playhouse_mjx as ph
from playhouse_mjx.expert import gate
from playhouse_mjx.language import prompts as P

GAMES = 8
POOLED_MIN = 0.90


def test_expert_passes_small_gate():
  cfg = ph.tiny_config()
  names = gate.default_prompts(cfg)
  runner = gate.Runner(cfg)
  ids = np.arange(GAMES)
  keys = np.concatenate([np.asarray(gate.game_keys(0, n, ids)) for n in names])
  masks = np.concatenate([np.broadcast_to(gate.prompt_variants(n), (GAMES, len(P.VARIANT_NAMES)))
                          for n in names])
  out = runner(keys, masks)
  ok, success = out['ok'].astype(bool), out['success'].astype(bool)
  assert ok.sum() >= 0.8 * len(ok), 'the setter found too few feasible instructions'
  pooled = success[ok].mean()
  per_prompt = {}
  for j, n in enumerate(names):
    sl = slice(j * GAMES, (j + 1) * GAMES)
    per_prompt[n] = (int(success[sl][ok[sl]].sum()), int(ok[sl].sum()))
  assert pooled >= POOLED_MIN, per_prompt
  for n, (won, played) in per_prompt.items():
    assert won >= played - 2, (n, per_prompt)


def test_prompt_names_are_checked():
  try:
    gate.prompt_variants('fly')
  except ValueError as e:
    assert 'valid prompts' in str(e) and 'go' in str(e)
  else:
    raise AssertionError('unknown prompt accepted')
