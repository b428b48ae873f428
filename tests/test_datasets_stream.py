"""The accelerator stream: batch layout, determinism, auto-reset with is_first, agreement with rollouts."""
import chex
import jax
import numpy as np
import pytest

from playhouse_mjx import specs
from playhouse_mjx.datasets import fake, stream, windows

B, K, STEPS = 3, 5, 40  # an episode = 5 macro steps (4 after an offset), so resets happen


@pytest.fixture(scope='module')
def st():
  cfg = fake.fake_config(STEPS)
  cfg.render_every_step = False
  return stream.Stream(fake.FakeEnv(cfg), fake.FakeExpert, batch_size=B, seq_len=K)


def _run(st, key, n):
  ss = st.init(key)
  out = []
  for _ in range(n):
    b, ss = st.next(ss)
    out.append(jax.device_get(b))
  return out, ss


def test_shapes_and_dtypes(st):
  (b,), ss = _run(st, jax.random.PRNGKey(0), 1)
  want = windows.batch_spec(B, K)
  got = jax.tree.map(lambda x: (x.shape, np.dtype(x.dtype)), b)
  assert got == jax.tree.map(lambda sd: (sd[0], np.dtype(sd[1])),
                             want,
                             is_leaf=lambda x: isinstance(x, tuple))
  assert int(ss.calls) == 1
  assert b['is_first'][:, 0].all() and not b['is_first'][:, 1].any()  # first cut: >= 2 macro steps


def test_deterministic_and_key_dependent(st):
  a, _ = _run(st, jax.random.PRNGKey(1), 3)
  b, _ = _run(st, jax.random.PRNGKey(1), 3)
  c, _ = _run(st, jax.random.PRNGKey(2), 1)
  chex.assert_trees_all_equal(a, b)
  assert not np.array_equal(a[0]['action']['move'], c[0]['action']['move'])


def test_auto_reset(st):
  bs, ss = _run(st, jax.random.PRNGKey(3), 3)
  first = np.concatenate([b['is_first'] for b in bs], axis=1)  # [B, 3K]
  mask = np.concatenate([b['mask'] for b in bs], axis=1)
  assert mask.all()  # fake episodes end on a macro boundary or are reset before
  for r in range(B):
    starts = np.flatnonzero(first[r])
    assert starts[0] == 0 and len(starts) >= 3
    assert 2 <= starts[1] <= 5  # the first episode is cut at 2 .. 5 macro steps (stagger)
    assert set(np.diff(starts)[1:]) <= {4, 5}  # then 5 macro steps, or 4 after a non-zero offset
  assert (np.asarray(ss.env.t) <= STEPS).all()


def test_stagger_desynchronises_the_envs():
  """Without stagger all envs start together and stay in step; with it their episodes part."""
  cfg = fake.fake_config(STEPS)
  cfg.render_every_step = False
  n = 16
  for stagger in (False, True):
    s = stream.Stream(fake.FakeEnv(cfg),
                      fake.FakeExpert,
                      batch_size=n,
                      seq_len=K,
                      offsets=False,
                      stagger=stagger)
    bs, _ = _run(s, jax.random.PRNGKey(7), 2)
    first = np.concatenate([b['is_first'] for b in bs], axis=1)  # [n, 2K]
    phases = {tuple(row) for row in first}
    assert (len(phases) == 1) != stagger, (stagger, phases)


def test_replay_matches_stream():
  """Replaying the streamed actions from the episode's reset state gives the streamed frames/texts."""
  cfg = fake.fake_config(STEPS)
  cfg.render_every_step = False
  env = fake.FakeEnv(cfg)
  s0 = stream.Stream(env, fake.FakeExpert, batch_size=2, seq_len=K, offsets=False, stagger=False)
  key = jax.random.PRNGKey(5)
  b, _ = s0.next(s0.init(key))
  b = jax.device_get(b)
  reset, step, render = jax.jit(env.reset), jax.jit(env.step), jax.jit(env.render)
  for r in range(2):
    _, k_reset, _ = jax.random.split(jax.random.split(key, 2)[r], 3)
    s = reset(k_reset)
    for k in range(K):
      got = np.asarray(render(s)).astype(int)  # jit vs in-scan float rounding: allow 1 level
      np.testing.assert_allclose(got, b['obs']['rgb'][r, k].astype(int), atol=1)
      np.testing.assert_array_equal(np.asarray(s.obs['text']), b['obs']['text'][r, k])
      for j in range(8):
        a = specs.noop_action()
        for name in windows.MOVEMENT_KEYS:
          a[name] = b['action'][name][r, k, j]
        s = step(s, a)
    assert b['is_first'][r, 0] and b['mask'][r].all()
  noop = b['action']['text_noop']
  said = b['action']['text'][noop == 0]
  assert said.size and (said[:, :2] > 0).all() and not said[:, 2:].any()


def test_bad_args():
  cfg = fake.fake_config(8)
  with pytest.raises(ValueError, match='episode_steps'):
    stream.Stream(fake.FakeEnv(cfg), fake.FakeExpert, batch_size=1, seq_len=1)
  with pytest.raises(ValueError, match='batch_size'):
    stream.Stream(fake.FakeEnv(fake.fake_config(40)), fake.FakeExpert, batch_size=0, seq_len=1)


def test_make_batches_interface(st):
  make = stream.make_batches(st, seed=1)
  a, b = next(make(0)), next(make(0))
  assert isinstance(a['mask'], np.ndarray)
  chex.assert_trees_all_equal(a, b)
