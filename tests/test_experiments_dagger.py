"""experiments.dagger end to end on the fake env: rounds written by the agent's checkpoints,
training continued on the run's set plus the rounds, a rerun resumes without redoing a round."""
import json
import os

import pytest

from experiments import dagger
from experiments import train as train_lib
from experiments.configs import mia
from playhouse_mjx.datasets import fake, writer


def _cfg():
  c = mia.get_config('tiny')
  c.env = fake.fake_config(48)
  c.train.update(steps=6, ckpt_every=2, keep=5, log_every=2, val_every=100, prefetch=0)
  c.data.update(episodes=4, val_episodes=2)
  c.dagger.update(rounds=2, episodes=2, batch=2, steps=2)
  return c


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_dagger_rounds_train_on_the_union_and_resume(tmp_path):
  w = str(tmp_path / 'run')
  for split, n in (('train', 4), ('val', 2)):
    os.makedirs(os.path.join(w, 'data'), exist_ok=True)
    fake.write_fake_dataset(os.path.join(w, 'data', split), episodes=n, episode_steps=48)
  c = _cfg()
  with pytest.raises(SystemExit, match='no checkpoint'):
    dagger.run(c, w, env_factory=fake.FakeEnv, expert_factory=lambda cfg: fake.FakeExpert)
  train_lib.run(c, w, stop_at=2)
  out = dagger.run(c, w, env_factory=fake.FakeEnv, expert_factory=lambda cfg: fake.FakeExpert)
  assert out['end_step'] == 6
  log = json.load(open(os.path.join(w, 'dagger', 'rounds.json')))
  assert log['first_step'] == 2 and [r['driver_step'] for r in log['rounds']] == [2, 4]
  for d in dagger.round_dirs(c, w):
    assert len(writer.episode_table(d)) == 2
  # what the last round trained on: the run's 4 episodes and both rounds' 2
  ld = train_lib._disk_batches(c, os.path.join(w, 'data', 'train'), 0, 1.0,
                               tuple(dagger.round_dirs(c, w)))(0)
  assert len(ld.source) == 8 and sorted(ld.episodes) == list(range(8))
  assert any(e >= 4 for b in range(4) for e, _, _ in ld.windows_of(b))
  rows = [json.loads(l) for l in open(os.path.join(w, 'metrics.jsonl'))]
  assert [r['step'] for r in rows if 'loss/total' in r][-1] == 6
  # a rerun finds every round done and every step trained: nothing is written again
  before = os.path.getmtime(os.path.join(w, 'dagger', 'round_0', 'dataset_info.json'))
  dagger.run(c, w, env_factory=fake.FakeEnv, expert_factory=lambda cfg: fake.FakeExpert)
  assert os.path.getmtime(os.path.join(w, 'dagger', 'round_0', 'dataset_info.json')) == before
  c.dagger.rounds = 3
  with pytest.raises(SystemExit, match='train.steps'):
    dagger.run(c, w, env_factory=fake.FakeEnv, expert_factory=lambda cfg: fake.FakeExpert)
