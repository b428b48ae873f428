"""Train step: loss decreases on a fixed batch, non-finite steps change nothing, exact resume."""
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mia_jax
from experiments.configs import mia as mia_configs
from mia_jax import trainer


def tiny():
  c = mia_configs.get_config('tiny')
  c.train.update(batch_size=2, unroll=3, lr=3e-3, warmup=1, steps=50)
  return c


@pytest.fixture(scope='module')
def stepper():
  c = tiny()
  return c, jax.jit(mia_jax.make_train_step(c, axis_name=None))


def test_loss_decreases_on_a_fixed_batch(stepper):
  c, step = stepper
  state = mia_jax.create_train_state(c, jax.random.key(0))
  batch = mia_jax.fake_batch(c, jax.random.key(1))
  first = None
  for _ in range(8):
    state, m = step(state, batch)
    first = float(m['loss/total']) if first is None else first
    assert np.isfinite(float(m['loss/total'])) and float(m['finite']) == 1.0
  assert float(m['loss/total']) < 0.9 * first, (first, float(m['loss/total']))
  assert int(state.step) == 8
  for k in ('loss/move', 'loss/look', 'loss/rotate', 'loss/push_pull', 'loss/grab', 'loss/text',
            'loss/cr', 'acc/cr', 'grad_norm', 'lr'):
    assert k in m


def test_non_finite_step_leaves_state_unchanged(stepper):
  c, step = stepper
  state = mia_jax.create_train_state(c, jax.random.key(0))
  leaf = state.params['cls']
  bad = state.replace(params={**state.params, 'cls': jnp.full_like(leaf, jnp.nan)})
  new, m = step(bad, mia_jax.fake_batch(c, jax.random.key(1)))
  assert float(m['finite']) == 0.0
  assert int(new.step) == 0
  same = jax.tree.map(lambda a, b: bool(jnp.array_equal(a, b, equal_nan=True)), new.params,
                      bad.params)
  assert all(jax.tree.leaves(same))


def test_resume_is_exact(tmp_path):
  c = tiny()
  c.train.update(steps=4, ckpt_every=2, keep=2, log_every=2)
  starts = {'a': [], 'b': []}  # batches are read ahead (train.prefetch): count the iterators

  def batches(tag):
    make = mia_jax.fake_batches(c, seed=7)

    def f(start):
      starts[tag].append(start)
      yield from make(start)

    return f

  straight, _ = trainer.train(c, str(tmp_path / 'a'), batches('a'), progress=False)
  _, s1 = trainer.train(c, str(tmp_path / 'b'), batches('b'), stop_at=2, progress=False)
  assert s1['end_step'] == 2 and s1['last_checkpoint'] == 2
  resumed, s2 = trainer.train(c, str(tmp_path / 'b'), batches('b'), progress=False)
  assert s2['start_step'] == 2
  assert starts == {'a': [0], 'b': [0, 2]}
  eq = jax.tree.map(lambda x, y: bool(np.array_equal(np.asarray(x), np.asarray(y))),
                    straight.params, resumed.params)
  assert all(jax.tree.leaves(eq))
  assert int(resumed.step) == 4
  rows = [json.loads(l) for l in open(tmp_path / 'b' / 'metrics.jsonl')]
  assert [r['step'] for r in rows] == [2, 4]
  assert all(np.isfinite(r['loss/total']) and r['steps_per_s'] > 0 for r in rows)
  assert os.listdir(tmp_path / 'b' / 'tb')


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_carried_state_and_grad_accum():
  c = tiny()
  c.train.update(batch_size=4, carry_state=True, grad_accum=2)
  step = jax.jit(mia_jax.make_train_step(c, axis_name=None))
  state = mia_jax.create_train_state(c, jax.random.key(0))
  assert state.carry[0][0].shape == (4, c.model.memory_sizes[0])
  state, m = step(state, mia_jax.fake_batch(c, jax.random.key(1)))
  assert np.isfinite(float(m['loss/total'])) and float(jnp.abs(state.carry[-1][1]).sum()) > 0
  zero = state.replace(carry=jax.tree.map(jnp.zeros_like, state.carry))
  cont = mia_jax.fake_batch(c, jax.random.key(2))
  cont['is_first'] = jnp.zeros_like(cont['is_first'])  # continues the previous windows
  loss = lambda s, b: float(step(s, b)[1]['loss/total'])
  assert abs(loss(state, cont) - loss(zero, cont)) > 1e-4  # the carried state is used
  fresh = mia_jax.fake_batch(c, jax.random.key(2))  # is_first at t=0: state reset
  np.testing.assert_allclose(loss(state, fresh), loss(zero, fresh), rtol=1e-6)


def test_time_limit_stops_with_a_checkpoint(tmp_path):
  """A wall-clock limit ends the run early but cleanly: checkpointed, logged, resumable."""
  c = tiny()
  c.train.update(steps=50, ckpt_every=100, keep=2, log_every=100)
  _, s = trainer.train(c,
                       str(tmp_path),
                       mia_jax.fake_batches(c, seed=1),
                       progress=False,
                       time_limit_s=0.0)
  assert s['end_step'] == 1 and s['last_checkpoint'] == 1 and 'time limit' in s['stopped']
  rows = [json.loads(l) for l in open(tmp_path / 'metrics.jsonl')]
  assert [r['step'] for r in rows] == [1]
  _, s2 = trainer.train(c,
                        str(tmp_path),
                        mia_jax.fake_batches(c, seed=1),
                        progress=False,
                        stop_at=3)
  assert s2['start_step'] == 1 and s2['end_step'] == 3


def test_sigterm_stops_with_a_checkpoint_and_restores_the_handler(tmp_path):
  """SIGTERM (a scheduler's preemption, `kill`) mid-run: the step finishes, the run checkpoints
  and returns cleanly; the previous SIGTERM handler is back afterwards."""
  import signal
  c = tiny()
  c.train.update(steps=50, ckpt_every=100, keep=2, log_every=100, prefetch=0)  # read in step
  base = mia_jax.fake_batches(c, seed=1)

  def batches(start):
    for i, b in enumerate(base(start)):
      if i == 2:  # while step 3's batch is fetched
        os.kill(os.getpid(), signal.SIGTERM)
      yield b

  before = signal.getsignal(signal.SIGTERM)
  _, s = trainer.train(c, str(tmp_path), batches, progress=False)
  assert s['end_step'] == 3 and s['last_checkpoint'] == 3 and 'SIGTERM' in s['stopped']
  assert signal.getsignal(signal.SIGTERM) == before


@pytest.mark.parametrize('how', ['exhausted', 'raises'])
def test_a_broken_data_iterator_leaves_closed_logs_and_a_restorable_checkpoint(
    tmp_path, how, monkeypatch):
  """The loop ends on the data (exhausted at step 3, or an error there): the exception reaches the
  caller with the summary, the log, TensorBoard writer and checkpointer are closed, metrics.jsonl
  holds whole rows, and the step-2 checkpoint restores."""
  import builtins
  import tensorboardX
  opened = []

  def recording(cls):

    class Recording(cls):

      def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.closed_by_test = False
        opened.append(self)

      def close(self):
        self.closed_by_test = True
        return super().close()

    return Recording

  def recording_open(*a, **k):
    f = builtins.open(*a, **k)
    opened.append(f)
    return f

  monkeypatch.setattr(trainer, 'open', recording_open, raising=False)
  monkeypatch.setattr(tensorboardX, 'SummaryWriter', recording(tensorboardX.SummaryWriter))
  monkeypatch.setattr(trainer, 'Checkpointer', recording(trainer.Checkpointer))
  c = tiny()
  c.train.update(steps=6, ckpt_every=2, keep=2, log_every=1)

  def batches(start):
    for i, b in enumerate(mia_jax.fake_batches(c, seed=3)(start)):
      if start + i == 3:
        if how == 'raises':
          raise OSError('disk gone')
        return
      yield b

  want = trainer.DataExhausted if how == 'exhausted' else OSError
  with pytest.raises(want) as err:
    trainer.train(c, str(tmp_path), batches, progress=False)
  assert len(opened) == 3, opened  # metrics.jsonl, the writer, the checkpointer
  assert all(f.closed_by_test if hasattr(f, 'closed_by_test') else f.closed for f in opened)
  monkeypatch.undo()
  s = err.value.summary
  assert s['end_step'] == 3 and s['last_checkpoint'] == 2, s
  assert want.__name__ in s['stopped']
  rows = [json.loads(l) for l in open(tmp_path / 'metrics.jsonl')]
  assert [r['step'] for r in rows] == [1, 2, 3]
  # resume: the checkpoint of step 2 restores and training continues from it
  _, s2 = trainer.train(c,
                        str(tmp_path),
                        mia_jax.fake_batches(c, seed=3),
                        progress=False,
                        stop_at=4)
  assert s2['start_step'] == 2 and s2['end_step'] == 4 and s2['stopped'] == 'done'


def _damage(step_dir):
  """Cut the largest file of a checkpoint step (an array shard) in half, as a full disk or an
  interrupted copy leaves it; the step's metadata stays whole."""
  files = [os.path.join(r, n) for r, _, ns in os.walk(step_dir) for n in ns]
  path = max(files, key=os.path.getsize)
  with open(path, 'r+b') as f:
    f.truncate(os.path.getsize(path) // 2)


def test_a_damaged_newest_checkpoint_is_moved_aside_and_training_resumes_from_the_one_before(
    tmp_path, capsys):
  from mia_jax.checkpoint import NoIntactCheckpoint
  c = tiny()
  c.train.update(steps=4, ckpt_every=2, keep=2, log_every=2)
  make = mia_jax.fake_batches(c, seed=4)
  trainer.train(c, str(tmp_path / 'a'), make, progress=False)
  ckpt = tmp_path / 'a' / 'ckpt'
  assert sorted(os.listdir(ckpt)) == ['2', '4']
  _damage(ckpt / '4')
  c.train.steps = 6
  _, s = trainer.train(c, str(tmp_path / 'a'), make, progress=False)
  assert s['start_step'] == 2 and s['end_step'] == 6
  err = capsys.readouterr().err
  assert 'checkpoint step 4' in err and 'moved to' in err
  assert os.listdir(tmp_path / 'a' / 'ckpt.damaged') == ['4']  # kept, not deleted
  # every step damaged: one short error naming the steps tried and the way out
  for step in os.listdir(ckpt):
    _damage(ckpt / step)
  c.train.steps = 8
  with pytest.raises(NoIntactCheckpoint, match=r'tried step 6 .*step 4 .*--overwrite'):
    trainer.train(c, str(tmp_path / 'a'), make, progress=False)
