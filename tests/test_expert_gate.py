"""The expert gate on a small sample: the real Playhouse, the real setter and judge, tiny config.

Every prompt type the config enables gets GAMES fresh games, position (the hardest: on / in /
under / near placements) POSITION_GAMES, plus FORMER_FAILURES (tiny-house games, seed 0, that the
expert before the placement / upright-carry / rim-view work lost), in ONE vmapped batch (one
compile). The expert must succeed, as scored by the game's judge, in >= POOLED_MIN of the feasible
sampled games pooled over all prompts, miss at most one sampled game of each prompt type, and win
every feasible former failure.

Why not the 98% gate per prompt: with 8 games per prompt one unlucky house is 12.5% of that
prompt; the full gate is measured by benchmarks/bench_expert_gate.py (benchmarks/results/
expert_gate_cpu.jsonl: 1,000 games per prompt, default house, every prompt type 1.00;
expert_gate_tiny_cpu.jsonl: 256 games, tiny house, 1.00). The former failures make the test fail
on that older expert (it loses them again), which the sampled games alone did not. The games are
fixed keys, so the test is deterministic. Compiling reset + setter + expert + physics dominates
the runtime on CPU.
"""
import jax
import numpy as np
import pytest

import playhouse_mjx as ph
from playhouse_mjx.expert import gate
from playhouse_mjx.language import prompts

GAMES = 8
POSITION_GAMES = 24
POOLED_MIN = 0.97
# prompt -> game ids lost by the earlier expert (bench_expert_gate.py --config tiny --games 256).
FORMER_FAILURES = {
    'position': [7, 77, 100, 144, 151, 190, 200, 208, 246],
    'bring': [195],
    'together': [4, 117, 221],
    'show': [243]
}


@pytest.mark.slow  # minutes of CPU compiles: started first (conftest.py)
def test_expert_passes_small_gate():
  cfg = ph.tiny_config()
  names = gate.default_prompts(cfg)
  runner = gate.Runner(cfg)
  counts = [POSITION_GAMES if n == 'position' else GAMES for n in names]
  games = [(n, i) for n, k in zip(names, counts) for i in range(k)]
  n_sampled = len(games)
  games += [(n, i) for n, ids in FORMER_FAILURES.items() for i in ids]
  keys = np.concatenate([np.asarray(gate.game_keys(0, n, [i])) for n, i in games])
  masks = np.stack([gate.prompt_variants(n) for n, _ in games])
  out = runner(keys, masks)
  ok, success = out['ok'].astype(bool), out['success'].astype(bool)
  lost = [
      g for g, o, s in zip(games[n_sampled:], ok[n_sampled:], success[n_sampled:]) if o and not s
  ]
  assert ok[n_sampled:].sum() >= 0.8 * (len(games) - n_sampled), 'former failures now infeasible'
  assert not lost, ('former failures lost again', lost)
  ok, success = ok[:n_sampled], success[:n_sampled]
  assert ok.sum() >= 0.8 * len(ok), 'the setter found too few feasible instructions'
  pooled = success[ok].mean()
  per_prompt, start = {}, 0
  for n, k in zip(names, counts):
    sl = slice(start, start + k)
    per_prompt[n] = (int(success[sl][ok[sl]].sum()), int(ok[sl].sum()))
    start += k
  assert pooled >= POOLED_MIN, per_prompt
  for n, (won, played) in per_prompt.items():
    assert won >= played - 1, (n, per_prompt)


def test_prompt_names_are_checked():
  try:
    gate.prompt_variants('fly')
  except ValueError as e:
    assert 'valid prompts' in str(e) and 'go' in str(e)
  else:
    raise AssertionError('unknown prompt accepted')


def test_gate_types_turn_on_the_switches_their_games_need():
  cfg = ph.tiny_config()
  assert not cfg.enable_clear and not cfg.enable_drum
  assert gate.default_prompts(cfg) == [p for p in prompts.PROMPTS if p != 'clear']
  clear, drum = gate.type_config(cfg, 'clear'), gate.type_config(cfg, 'drum_lift')
  assert clear.enable_clear and not clear.enable_drum
  assert drum.enable_drum and not drum.enable_clear
  assert not cfg.enable_clear and not cfg.enable_drum  # the base config is left alone
  assert gate.default_prompts(drum) == [p for p in gate.TYPES if p != 'clear']
  np.testing.assert_array_equal(gate.prompt_variants('drum_lift'), gate.prompt_variants('lift'))
  assert gate.drum_only('drum_color') and not gate.drum_only('color')
  # a prompt's games keep their keys; the drum types get their own
  want = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(0), prompts.PROMPT_ID['lift']), 3)
  np.testing.assert_array_equal(gate.game_keys(0, 'lift', [3])[0], want)
  assert not np.array_equal(gate.game_keys(0, 'drum_lift', [3]), gate.game_keys(0, 'lift', [3]))
  with pytest.raises(ValueError, match='drum_color'):
    gate.check_type('drum_colour')
