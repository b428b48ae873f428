"""MIA model: parameter counts, output shapes (eval_shape, no compile), losses' masks, actor."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mia_jax
from experiments.configs import mia as mia_configs
from mia_jax import losses as L
from mia_jax.train_step import shift_batch
from playhouse_mjx import specs

PAPER_M = {
    'baseline': 57,
    'no_language': 56,
    'no_vision': 52,
    'no_cr': 56,
    'flat': 66,
    'low_res': 57,
    'size_5m': 5,
    'size_16m': 16,
    'size_56m': 56,
    'size_121m': 121
}


def tiny(**model):
  c = mia_configs.get_config('tiny')
  c.train.update(batch_size=2, unroll=3)
  c.model.update(**model)
  return c


@pytest.mark.parametrize('variant', sorted(PAPER_M))
def test_parameter_counts_match_paper(variant):
  n = mia_jax.count_parameters(mia_configs.get_config(variant)) / 1e6
  assert abs(n - PAPER_M[variant]) <= 0.1 * PAPER_M[variant], (variant, n)


def test_ablations_remove_the_right_parts():
  by = lambda v: mia_jax.count_parameters(mia_configs.get_config(v), by_module=True)
  base = by('baseline')
  assert 'vision' in base and 'vision' not in by('no_vision')
  assert 'text_embed' in base and 'text_embed' not in by('no_language')
  assert 'discriminator' in base and 'discriminator' not in by('no_cr')
  assert 'move_core' in base and 'move_core' not in by('flat')


def test_unknown_variant_and_bad_config_raise():
  with pytest.raises(ValueError, match='valid variants'):
    mia_configs.get_config('huge')
  c = mia_configs.get_config('tiny')
  c.model.mmt_heads = 3
  with pytest.raises(ValueError, match='model.width'):
    mia_jax.build_model(c)
  c = tiny(hierarchical=False, substep_feedback=True)
  with pytest.raises(ValueError, match='substep_feedback=True needs model.hierarchical'):
    mia_jax.build_model(c)
  for bad in (('grab', 'rotate'), (), ('grab', 'grab')):
    with pytest.raises(ValueError, match='model.feedback_keys'):
      mia_jax.build_model(tiny(substep_feedback=True, feedback_keys=bad))


@pytest.mark.parametrize('model', [{}, {
    'hierarchical': False
}, {
    'use_vision': False
}, {
    'use_language': False
}, {
    'use_cr': False
}, {
    'vision_strides': (1, 1, 2, 2)
}, {
    'substep_feedback': True
}])
def test_forward_output_shapes(model):
  c = tiny(**model)
  b, k = 2, 3
  net = mia_jax.build_model(c)
  batch = mia_jax.data_spec(c)
  carry = jax.eval_shape(lambda: mia_jax.initial_carry(c, b))
  params = jax.eval_shape(lambda: mia_jax.create_train_state(c, jax.random.key(0)).params)
  out, new_carry = jax.eval_shape(
      lambda p, x, cc: net.apply({'params': p}, x, cc, x['obs']['text']), params, batch, carry)
  mv = out['movement']
  assert mv['move'].shape == (b, k, 8, 2, specs.MOVE_BINS)
  assert mv['look'].shape == (b, k, 8, 2, specs.LOOK_BINS)
  assert mv['rotate'].shape == (b, k, 8, 3, 3, 3)
  assert mv['push_pull'].shape == (b, k, 8, 3, 3)
  assert mv['grab'].shape == mv['move_noop'].shape == (b, k, 8, 2)
  assert out['text'].shape == (b, k, specs.SOLVER_TEXT_LEN, specs.VOCAB_SIZE)
  assert out['text_noop'].shape == (b, k, 2)
  assert ('cr_match' in out) == c.model.use_cr
  if c.model.use_cr:
    assert out['cr_match'].shape == out['cr_mismatch'].shape == (b, k)
  assert jax.tree.map(lambda x: x.shape, new_carry) == jax.tree.map(lambda x: x.shape, carry)


def test_text_token_mask_stops_after_first_pad():
  tok = jnp.array([[5, 7, 0, 0, 3], [0, 0, 0, 0, 0], [1, 2, 3, 4, 5]])
  m = np.asarray(L.text_token_mask(tok))
  np.testing.assert_array_equal(m, [[1, 1, 1, 0, 0], [1, 0, 0, 0, 0], [1, 1, 1, 1, 1]])


def test_cr_mismatch_is_a_modular_shift():
  x = jnp.arange(5)[:, None] * jnp.ones((5, 3), jnp.int32)
  np.testing.assert_array_equal(np.asarray(shift_batch(x, None))[:, 0], [1, 2, 3, 4, 0])
  text = jnp.array([[1, 0], [1, 0], [2, 0], [0, 0]])
  mm, mx = L.cr_masks(text, shift_batch(text, None), jnp.ones((4,), bool))
  np.testing.assert_array_equal(np.asarray(mm), [1, 1, 1, 0])  # row 3: setter silent
  # row 0 shifted = row 1 (same words: not a mismatch); row 2 -> row 3 (silent): excluded.
  np.testing.assert_array_equal(np.asarray(mx), [0, 1, 0, 0])


@pytest.fixture(scope='module')
def loss_fn():
  c = tiny()
  net = mia_jax.build_model(c)
  params = mia_jax.create_train_state(c, jax.random.key(0)).params

  @jax.jit
  def f(batch):
    cr = shift_batch(batch['obs']['text'], None)
    out, _ = net.apply({'params': params}, batch, mia_jax.initial_carry(c, 2), cr)
    return L.losses(out, batch, c.loss, 0, cr)[1]

  return c, f


def test_padding_steps_contribute_nothing(loss_fn):
  c, f = loss_fn
  a = mia_jax.fake_batch(c, jax.random.key(1), pad_tail=1)
  b = mia_jax.fake_batch(c, jax.random.key(2), pad_tail=1)
  pad = ~a['mask']
  mix = jax.tree.map(lambda x, y: jnp.where(pad.reshape(pad.shape + (1,) * (x.ndim - 2)), y, x), a,
                     b)
  mix['mask'], mix['is_first'] = a['mask'], a['is_first']
  ma, mm = f(a), f(mix)
  for k in ma:
    if k.startswith('loss/'):
      np.testing.assert_allclose(ma[k], mm[k], rtol=1e-5, atol=1e-6, err_msg=k)
  # ...while changing a valid step does change the losses (the test can fail).
  valid = jax.tree.map(lambda x, y: jnp.where(pad.reshape(pad.shape + (1,) * (x.ndim - 2)), x, y),
                       a, b)
  valid['mask'], valid['is_first'] = a['mask'], a['is_first']
  assert abs(float(f(valid)['loss/total']) - float(ma['loss/total'])) > 1e-3
  assert all(np.isfinite(float(v)) for v in ma.values())


def test_noop_gates_movement_losses(loss_fn):
  c, f = loss_fn
  a = mia_jax.fake_batch(c, jax.random.key(3))
  a['action']['move_noop'] = jnp.ones_like(a['action']['move_noop'])
  a['action']['text_noop'] = jnp.ones_like(a['action']['text_noop'])
  m = f(a)
  for h in ('move', 'look', 'rotate', 'push_pull', 'grab', 'text'):
    assert float(m[f'loss/{h}']) == 0.0, h
  assert float(m['loss/move_noop']) > 0 and float(m['loss/text_noop']) > 0


def _actor_inputs(n):
  """(init_carry, act, params, obs for n envs) of the tiny agent with random weights."""
  c = tiny()
  init_carry, act = mia_jax.make_actor(c)
  params = mia_jax.create_train_state(c, jax.random.key(0)).params
  obs = {
      'rgb': jax.random.randint(jax.random.key(1), (n, 72, 96, 3), 0, 256).astype(jnp.uint8),
      'text': jnp.tile(jnp.arange(32)[None] % 7, (n, 1)).astype(jnp.int32)
  }
  return init_carry, act, params, obs


def test_actor_shapes_ranges_under_vmap_and_jit():
  n = 3
  init_carry, act, params, obs = _actor_inputs(n)
  f = jax.jit(jax.vmap(act, in_axes=(None, 0, 0, 0)))
  keys = jax.random.split(jax.random.key(2), n)
  a, carry = f(params, init_carry(n), obs, keys)
  a2, carry2 = f(params, init_carry(n), obs, keys)
  for k, (shape, nvals) in specs.ACTION_SPEC.items():
    want = (n,) + ((specs.MACRO,) + shape if k in specs.MOVEMENT_KEYS else shape)
    assert a[k].shape == want and a[k].dtype == jnp.int32, k
    assert int(a[k].min()) >= 0 and int(a[k].max()) < nvals, k
    np.testing.assert_array_equal(a[k], a2[k])  # same key -> same actions
  t = np.asarray(a['text'])
  for row, noop in zip(t, np.asarray(a['text_noop'])):
    if noop:
      assert not row.any()
    pads = np.flatnonzero(row == 0)
    if len(pads):
      assert not row[pads[0]:].any()  # all pad after the first pad
  assert jax.tree.map(lambda x: x.shape, carry) == jax.tree.map(lambda x: x.shape, init_carry(n))
  assert float(jnp.abs(carry[0][1]).sum()) > 0  # memory moved
  a3, _ = f(params, carry, obs, keys)  # a new carry gives a different distribution
  assert any(not np.array_equal(a3[k], a[k]) for k in a)


def test_actor_names_a_bad_observation():
  """The actor takes one env's uint8 frame and int tokens: a batch without vmap, or a float frame
  (an image scaled to [0, 1]), stops at trace time with the fix instead of acting on it."""
  init_carry, act = mia_jax.make_actor(tiny())
  carry, key = jax.tree.map(lambda x: x[0], init_carry(1)), jax.random.key(0)
  rgb = jnp.zeros((72, 96, 3), jnp.uint8)
  text = jnp.zeros((32,), jnp.int32)
  cases = ((dict(rgb=rgb[None], text=text), r"'rgb'\] has shape \(1, 72, 96, 3\).*vmap act"),
           (dict(rgb=rgb.astype(jnp.float32), text=text),
            r"'rgb'\] is float32.*uint8"), (dict(rgb=rgb), r"lacks the fields \['text'\]"))
  for obs, match in cases:
    with pytest.raises(ValueError, match=match):
      act(None, carry, obs, key)


def test_actor_unbatched_matches_vmapped():
  """Unbatched, the actor skips the text decoder on silent steps (lax.cond); vmapped, both sides
  run (select). Both paths must give the same actions, speaking or silent."""
  n = 8
  init_carry, act, params, obs = _actor_inputs(n)
  keys = jax.random.split(jax.random.key(3), n)
  batched, _ = jax.jit(jax.vmap(act, in_axes=(None, 0, 0, 0)))(params, init_carry(n), obs, keys)
  one = jax.jit(act)
  carry1 = jax.tree.map(lambda x: x[0], init_carry(1))
  for i in range(n):
    a, _ = one(params, carry1, jax.tree.map(lambda x: x[i], obs), keys[i])
    for k in a:
      np.testing.assert_array_equal(a[k], batched[k][i], err_msg=f'{k} of env {i}')
  noop = np.asarray(batched['text_noop'])
  assert 0 < noop.sum() < n, noop  # both branches were exercised (random weights: ~50% silent)


def test_soft_bins_are_a_distribution_centred_on_the_target():
  t = jnp.array([0, 50, 100])
  p = L.soft_bins(t, specs.MOVE_BINS, 1.5)
  np.testing.assert_allclose(np.asarray(p.sum(-1)), 1.0, rtol=1e-6)
  np.testing.assert_array_equal(np.asarray(jnp.argmax(p, -1)), [0, 50, 100])
  assert float(p[1, 49]) == pytest.approx(float(p[1, 51]))  # symmetric
  assert float(p[1, 49]) > 0.1 and float(p[1, 56]) < 1e-3  # neighbours share, far bins do not


def test_bin_sigma_rewards_near_misses(loss_fn):
  """With smoothing, logits peaked one bin off the target cost less than logits peaked far off;
  with hard labels both cost the same (the reason for the option)."""
  target = jnp.array([50])
  near = jax.nn.one_hot(jnp.array([51]), specs.MOVE_BINS) * 10.0
  far = jax.nn.one_hot(jnp.array([90]), specs.MOVE_BINS) * 10.0
  soft = lambda lg: float(L._soft_nll(lg, target, 1.5)[0])
  hard = lambda lg: float(L._soft_nll(lg, target, 0.0)[0])
  assert soft(near) < soft(far) - 1.0
  assert hard(near) == pytest.approx(hard(far))
  c, f = loss_fn
  m = f(mia_jax.fake_batch(c, jax.random.key(1)))
  assert 0.0 <= float(m['acc2/move']) <= 1.0 and float(m['acc2/move']) >= float(m['acc/move'])


def test_grab_edges_are_presses_and_releases_of_the_grab_in_force():
  """An edge is where the applied grab changes; a no-op sub-step keeps the grab in force, so
  0, 1, (no-op 0), 1, 0 has a press and a release, not four changes."""
  grab = jnp.array([0, 1, 0, 1, 1, 0, 0, 0], jnp.int32).reshape(1, 1, 8)
  noop = jnp.array([0, 0, 1, 0, 0, 0, 0, 0], jnp.int32).reshape(1, 1, 8)
  edges = np.asarray(L.grab_edges(grab, noop))[0, 0]
  np.testing.assert_array_equal(edges, [0, 1, 0, 0, 0, 1, 0, 0])
  # Across macro steps of the window: the press at the first sub-step of step 1 counts.
  g2 = jnp.zeros((1, 2, 8), jnp.int32).at[0, 1].set(1)
  np.testing.assert_array_equal(
      np.asarray(L.grab_edges(g2, jnp.zeros_like(g2))).ravel(), [0] * 8 + [1] + [0] * 7)


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_grab_edge_weight_scales_only_the_edge_terms(loss_fn):
  """loss.grab_edge multiplies the grab loss at presses and releases and nothing else."""
  c, _ = loss_fn
  net = mia_jax.build_model(c)
  params = mia_jax.create_train_state(c, jax.random.key(0)).params
  batch = mia_jax.fake_batch(c, jax.random.key(4))
  grab = jnp.zeros_like(batch['action']['grab']).at[:, :, 4:].set(1)  # one press a macro step
  batch['action'] = dict(batch['action'], grab=grab, move_noop=jnp.zeros_like(grab))
  cr = shift_batch(batch['obs']['text'], None)
  out, _ = net.apply({'params': params}, batch, mia_jax.initial_carry(c, 2), cr)
  loss_cfg = c.loss.copy_and_resolve_references()
  m1 = L.losses(out, batch, loss_cfg, 0, cr)[1]
  loss_cfg.grab_edge = 5.0
  m5 = L.losses(out, batch, loss_cfg, 0, cr)[1]
  edges = L.grab_edges(grab, batch['action']['move_noop']) & batch['mask'][..., None]
  nll = L._nll(out['movement']['grab'], grab)
  extra = float((4.0 * nll * edges).sum()) / grab.shape[0] / grab.shape[1]
  assert float(edges.sum()) > 0
  assert float(m5['loss/grab']) == pytest.approx(float(m1['loss/grab']) + extra, rel=1e-5)
  for k in ('loss/move', 'loss/look', 'loss/text', 'acc/grab'):
    assert float(m5[k]) == pytest.approx(float(m1[k]), rel=1e-6), k
  assert 0.0 < float(m1['frac/grab_edge']) < 1.0


def _feedback_agent(n, keys=('move_noop', 'grab', 'move', 'look')):
  """(config, net, variables, rgb [n, ...], text [n, 32]) of the tiny agent with
  model.substep_feedback of the fields `keys`."""
  c = tiny(substep_feedback=True, feedback_keys=keys)
  net = mia_jax.build_model(c)
  v = {'params': mia_jax.create_train_state(c, jax.random.key(0)).params}
  rgb = jax.random.randint(jax.random.key(1), (n, 72, 96, 3), 0, 256).astype(jnp.uint8)
  text = jnp.tile(jnp.arange(32)[None] % 7, (n, 1)).astype(jnp.int32)
  return c, net, v, rgb, text


def _one_step_batch(c, rgb, text, moves):
  """A K=1 training batch holding `moves` [n, 8, ...] as the actions of one observation."""
  n = rgb.shape[0]
  batch = jax.tree.map(jnp.zeros_like, mia_jax.example_batch(c, n, 1))
  batch['obs'] = {'rgb': rgb[:, None], 'text': text[:, None]}
  batch['action'].update({k: moves[k][:, None] for k in specs.MOVEMENT_KEYS})
  batch['is_first'] = jnp.ones((n, 1), bool)
  batch['mask'] = jnp.ones((n, 1), bool)
  return batch


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
@pytest.mark.parametrize('keys', [('move_noop', 'grab', 'move', 'look'), ('grab',)])
def test_substep_feedback_acting_is_the_teacher_forced_model(keys):
  """Acting (8 internal steps in sequence, each fed the one before) and training (fed the data's
  previous step) are one function: greedy actions are the argmax of the teacher-forced logits
  given those same actions, at every internal step and head; only `feedback_keys` get tables."""
  n = 3
  c, net, v, rgb, text = _feedback_agent(n, keys)
  assert sorted(v['params']['feedback']) == sorted(f'{k}_embed' for k in keys)
  carry = mia_jax.initial_carry(c, n)
  _, _, moves, _ = net.apply(v,
                             carry,
                             rgb,
                             text,
                             jax.random.key(2),
                             True,
                             method=mia_jax.MIA.observe)
  out, _ = net.apply(v, _one_step_batch(c, rgb, text, moves), carry)
  lg = {k: np.asarray(x[:, 0]).argmax(-1) for k, x in out['movement'].items()}
  code = lambda d: d[..., 0] * 9 + d[..., 1] * 3 + d[..., 2]
  want = {**lg, 'rotate': code(lg['rotate']), 'push_pull': code(lg['push_pull'])}
  for k in specs.MOVEMENT_KEYS:
    np.testing.assert_array_equal(np.asarray(moves[k]), want[k], err_msg=k)
  sampled = net.apply(v, carry, rgb, text, jax.random.key(3), method=mia_jax.MIA.observe)[2]
  assert any(not np.array_equal(sampled[k], moves[k]) for k in specs.MOVEMENT_KEYS)


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_substep_feedback_reaches_only_later_internal_steps():
  """A change to internal step 3's action changes the logits of steps 4-7 and none before."""
  n = 2
  c, net, v, rgb, text = _feedback_agent(n)
  carry = mia_jax.initial_carry(c, n)
  moves = {k: jnp.zeros((n, 8) + specs.ACTION_SPEC[k][0], jnp.int32) for k in specs.MOVEMENT_KEYS}
  flipped = dict(moves, grab=moves['grab'].at[:, 3].set(1))
  a = net.apply(v, _one_step_batch(c, rgb, text, moves), carry)[0]['movement']['grab'][:, 0]
  b = net.apply(v, _one_step_batch(c, rgb, text, flipped), carry)[0]['movement']['grab'][:, 0]
  diff = np.abs(np.asarray(a - b)).max(axis=(0, 2))
  assert (diff[:4] == 0).all() and (diff[4:] > 0).all(), diff
