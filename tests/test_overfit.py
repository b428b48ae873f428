"""Overfit and replay (experiments/overfit.py) at test size: the agent memorises two short
tiny-house episodes of the expert, then, closed loop and greedy in the same houses, solves what
the expert solved, its frames parting from the expert's only after its actions do.
A fault anywhere between the demonstrations and the agent's actions (labels out of step with
frames, the actor decoding other than the training forward, the evaluation's macro-step
timing) fails it."""
import pytest

from experiments import overfit
from experiments.configs import mia as mia_configs

pytestmark = pytest.mark.slow  # three CPU compiles (stream, train step, rollout) and ~500 steps


def test_memorise_then_replay(tmp_path):
  cfg = mia_configs.get_config('overfit')
  cfg.env.episode_steps = 96  # 12 macro steps per episode
  cfg.train.steps = 1500  # an upper bound: training stops once every head reaches target_acc
  cfg.overfit.update(progress=False, check_every=50)
  res = overfit.run(cfg, str(tmp_path))
  assert res['memorised'], res['acc']
  r = res['replay']['greedy']
  assert sum(r['expert_n_success']) >= 1, r  # something to reproduce
  assert r['success_ratio'] >= 0.8, r
  # Closed loop, the frames can only part from the expert's after the agent's actions have: an
  # action that differs at macro step k shows in the frame of step k + 1 at the earliest. Frames
  # differing first would mean the evaluation path does not replay what training saw.
  every = r['all_macro_equal']
  for fa, ff in zip(every['first_action_diff'], every['first_frame_diff']):
    assert ff is None or (fa is not None and ff > fa), every
