"""Overfit and replay (experiments/overfit.py) at test size: the agent memorises two short
tiny-house episodes of the expert, then, closed loop and greedy in the same houses, solves what
the expert solved and repeats its first 8 macro steps (same frames, same steering actions).
A fault anywhere between the demonstrations and the agent's actions (labels out of step with
frames, the actor decoding other than the training forward, the evaluation's macro-step
timing) fails it."""
import pytest

from experiments import overfit
from experiments.configs import mia as mia_configs

pytestmark = pytest.mark.slow  # three CPU compiles (stream, train step, rollout) and ~500 steps


def test_memorise_then_replay(tmp_path):
  cfg = mia_configs.get_config('overfit')
  cfg.data.episode_steps = 96  # 12 macro steps per episode
  cfg.train.steps = 1500  # an upper bound: training stops once every head reaches target_acc
  cfg.overfit.update(progress=False, check_every=50)
  res = overfit.run(cfg, str(tmp_path))
  assert res['memorised'], res['acc']
  r = res['replay']['greedy']
  assert sum(r['expert_n_success']) >= 1, r  # something to reproduce
  assert r['success_ratio'] >= 0.8, r
  first = r['first_macro_equal']
  n = cfg.overfit.compare_macro
  # The agent's first n macro steps are the expert's: the same frames, and the same movement,
  # look, grab and no-op choices on every env step (rotate / push_pull digits may be off where
  # teacher-forced accuracy is 0.99, not 1, with no effect on the frames).
  assert all(d is None or d >= n for d in first['first_frame_diff']), first
  for field in ('move', 'look', 'grab', 'move_noop', 'text_noop', 'text'):
    assert first[field] == 1.0, (field, first)
