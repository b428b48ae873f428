"""Playhouse API: jit/vmap shapes and dtypes, determinism, macro steps, configs, clipping."""
import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import playhouse_mjx as phx
from playhouse_mjx import config
from playhouse_mjx import specs

B = 4


class StubGame:
  """A tiny stand-in for playhouse_mjx.language.game (fast to compile): echoes the solver's text
  and pays reward 1 on odd steps, so the env's plumbing of actions and rewards is visible."""

  @staticmethod
  def empty_game():
    from playhouse_mjx.language import game
    return game.empty_game()

  @staticmethod
  def init_game(key, state, cfg):
    return StubGame.empty_game()

  @staticmethod
  def step_game(game, state, action, key, cfg):
    return game.replace(solver_text=action['text']), (state.t % 2).astype(jnp.float32)


@pytest.fixture(scope='module')
def env():
  return phx.Playhouse(config.tiny_config(), game=StubGame)


@pytest.fixture(scope='module')
def fns(env):
  return dict(reset=jax.jit(jax.vmap(env.reset)),
              step=jax.jit(jax.vmap(env.step)),
              macro=jax.jit(jax.vmap(env.macro_step)),
              reset1=jax.jit(env.reset),
              step1=jax.jit(env.step))


def test_real_language_game_plugs_in():
  env = phx.Playhouse(config.tiny_config())
  s = jax.jit(env.reset)(jax.random.PRNGKey(0))
  s = jax.jit(env.step)(s, env.noop_action())
  assert s.obs['text'].shape == (32,) and s.reward.dtype == jnp.float32 and int(s.t) == 1


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_reset_step_shapes_and_dtypes(env, fns):
  keys = jax.random.split(jax.random.PRNGKey(0), B)
  s = fns['reset'](keys)
  chex.assert_shape(s.obs['rgb'], (B, 72, 96, 3))
  chex.assert_shape(s.obs['text'], (B, 32))
  chex.assert_type([s.obs['rgb'], s.obs['text'], s.reward, s.done, s.t],
                   [jnp.uint8, jnp.int32, jnp.float32, jnp.bool_, jnp.int32])
  for k, (shape, dtype) in env.observation_spec.items():
    chex.assert_shape(s.obs[k], (B,) + shape)
    chex.assert_type(s.obs[k], dtype)
  s2 = fns['step'](s, specs.random_action(jax.random.PRNGKey(1), (B,)))
  chex.assert_trees_all_equal_shapes_and_dtypes(s, s2)  # same tree structure too
  assert np.all(np.asarray(s2.t) == 1)
  # the camera shows something (not a flat image)
  assert np.asarray(s.obs['rgb']).reshape(B, -1).std(-1).min() > 5


def test_different_keys_give_different_houses(fns):
  s = fns['reset'](jax.random.split(jax.random.PRNGKey(1), B))
  boxes = np.asarray(s.house.box_center)
  objs = np.asarray(s.objects.pos)
  for i in range(B):
    for j in range(i + 1, B):
      assert not np.array_equal(boxes[i], boxes[j]) or not np.array_equal(objs[i], objs[j])
      assert not np.array_equal(np.asarray(s.obs['rgb'][i]), np.asarray(s.obs['rgb'][j]))


def test_same_key_same_episode_bitwise(env, fns):
  keys = jax.random.split(jax.random.PRNGKey(7), B)
  acts = specs.random_action(jax.random.PRNGKey(8), (20, B))

  def run():
    s = fns['reset'](keys)
    for t in range(20):
      s = fns['step'](s, jax.tree.map(lambda x: x[t], acts))
    return s

  chex.assert_trees_all_equal(run(), run())


def test_macro_step_equals_8_steps_and_renders_once(env, fns, monkeypatch):
  """8 steps in one call, the same as 8 `step`s, and one render, after the 8th step: the render
  function is wrapped to report (from the compiled code, each time it runs) the step it renders."""
  from playhouse_mjx import render as render_lib
  rendered = []
  real = render_lib.render

  def counting(state, cfg):
    jax.debug.callback(lambda t: rendered.extend(np.ravel(np.asarray(t)).tolist()), state.t)
    return real(state, cfg)

  monkeypatch.setattr(render_lib, 'render', counting)
  macro = jax.jit(jax.vmap(env.macro_step))  # traced here, with the counting render
  keys = jax.random.split(jax.random.PRNGKey(3), B)
  s0 = fns['reset'](keys)
  acts = specs.random_action(jax.random.PRNGKey(4), (specs.MACRO, B))
  sm = jax.block_until_ready(macro(s0, jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), acts)))
  jax.effects_barrier()
  assert rendered == [specs.MACRO] * B, rendered  # once per env, of the final state
  s = s0
  for t in range(specs.MACRO):
    s = fns['step'](s, jax.tree.map(lambda x: x[t], acts))
  np.testing.assert_array_equal(np.asarray(sm.t), np.full(B, 8))
  chex.assert_trees_all_close((sm.objects, sm.solver), (s.objects, s.solver), atol=1e-5)
  assert np.mean(np.asarray(sm.obs['rgb']) != np.asarray(s.obs['rgb'])) < 0.01


@pytest.mark.slow  # a minute or more of CPU compiles: CI runs it after the README command
def test_step_and_macro_step_trace_once(env):
  """step/macro_step return states with the avals they were given, so a jitted step compiles once
  however many steps it runs and whichever house it steps; chex counts the traces and raises on a
  second one (shown live at the end with a state whose `t` has another dtype)."""
  chex.clear_trace_counter()

  @jax.jit
  @chex.assert_max_traces(n=1)
  def step(s, a):
    return env.step(s, a)

  @jax.jit
  @chex.assert_max_traces(n=1)
  def macro(s, a):
    return env.macro_step(s, a)

  reset = jax.jit(env.reset)
  for i, key in enumerate(jax.random.split(jax.random.PRNGKey(2), 2)):  # two houses
    s = reset(key)
    for t in range(3):
      s = step(s, specs.random_action(jax.random.PRNGKey(10 * i + t), ()))
    for t in range(2):
      s = macro(s, specs.random_action(jax.random.PRNGKey(10 * i + t), (specs.MACRO,)))
  assert int(s.t) == 3 + 2 * specs.MACRO
  with pytest.raises(AssertionError, match='traced > 1'):
    step(s.replace(t=s.t.astype(jnp.float32)), env.noop_action())
  chex.clear_trace_counter()


def test_render_every_step_false_keeps_rgb():
  cfg = config.tiny_config()
  cfg.render_every_step = False
  env = phx.Playhouse(cfg, game=StubGame)
  s = jax.jit(env.reset)(jax.random.PRNGKey(0))
  a = env.noop_action()
  a['move_noop'] = jnp.asarray(0)
  a['look'] = jnp.asarray([50, 25])  # turn right hard
  s2 = jax.jit(env.step)(s, a)
  np.testing.assert_array_equal(np.asarray(s2.obs['rgb']), np.asarray(s.obs['rgb']))
  assert float(s2.solver.yaw) != float(s.solver.yaw)
  assert not np.array_equal(np.asarray(env.render(s2)), np.asarray(s.obs['rgb']))


def test_out_of_range_actions_clipped_no_nan(env, fns):
  s = fns['reset'](jax.random.split(jax.random.PRNGKey(5), B))
  wild = {
      k: jnp.full((B,) + shape, v, jnp.int32) for v in (-10**6, 10**6)
      for k, (shape, _) in specs.ACTION_SPEC.items()
  }
  for v in (-10**6, 10**6, 7):
    a = {k: jnp.full((B,) + shape, v, jnp.int32) for k, (shape, _) in specs.ACTION_SPEC.items()}
    for _ in range(3):
      s = fns['step'](s, a)
    for leaf in jax.tree.leaves((s.objects, s.solver)):
      assert np.all(np.isfinite(np.asarray(leaf, np.float64)))
  assert np.all(np.abs(np.asarray(s.solver.pitch)) <= config.tiny_config().max_pitch + 1e-6)
  del wild


def test_specs_and_noop(env, fns):
  assert set(env.action_spec) == set(specs.ACTION_SPEC)
  a = env.noop_action((3,))
  assert a['move'].shape == (3, 2) and int(a['move_noop'][0]) == 1
  s = fns['reset1'](jax.random.PRNGKey(0))
  s2 = fns['step1'](s, env.noop_action())
  np.testing.assert_array_equal(np.asarray(s2.solver.pos), np.asarray(s.solver.pos))
  assert env.render_human(s).shape == tuple(env.cfg.human_view) + (3,)


@pytest.mark.parametrize('change,match', [
    (lambda a: a.pop('grab'), r"lacks the fields \['grab'\].*noop_action"),
    (lambda a: a.update(move=jnp.zeros((64, 2), jnp.int32)), r"'move'\] has shape \(64, 2\).*vmap"),
    (lambda a: a.update(look=jnp.zeros((2,), jnp.float32)), r"'look'\] is float32.*unit_to_bin"),
    (lambda a: a.update(text=0), r"'text'\] has shape \(\).*\(25,\)"),
])
def test_bad_actions_raise_at_the_boundary(env, change, match):
  """A researcher's own action dict is checked at trace time (static shapes): a missing field, a
  batched action given to one env, float values where bins are meant each name the fix."""
  a = env.noop_action()
  change(a)
  with pytest.raises(ValueError, match=match):
    env.step(None, a)  # the check comes before the state is read
  macro = {k: jnp.broadcast_to(jnp.asarray(v), (specs.MACRO,) + jnp.shape(v)) for k, v in a.items()}
  with pytest.raises(ValueError, match='actions'):
    env.macro_step(None, macro)
  with pytest.raises(ValueError, match=r'leading axis of 8'):
    env.macro_step(None, env.noop_action())


def test_the_action_check_passes_traced_actions():
  """Under jit and vmap the check reads tracers' static shapes and dtypes, never their values."""
  check = lambda a: specs.check_fields(a, specs.ACTION_SPEC, (), 'action', 'one env step')
  jax.jit(lambda a: check(a) or a['grab'])(specs.noop_action())
  jax.jit(jax.vmap(lambda a: check(a) or a['grab']))(specs.noop_action((3,)))
  with pytest.raises(ValueError, match="'move'"):
    jax.jit(lambda a: check(a) or a['grab'])(dict(specs.noop_action(), move=jnp.zeros(3, int)))


@pytest.mark.parametrize('field,value,match', [
    ('max_rooms', 0, 'max_rooms'),
    ('min_rooms', 0, 'min_rooms'),
    ('num_objects', 30, 'num_objects'),
    ('room_size', 3.0, 'room_size'),
    ('furniture_per_room', (3, 9), 'furniture_per_room'),
    ('substeps', 0, 'substeps'),
    ('hold_dist', (1.0, 0.5), 'hold_dist'),
    ('max_pitch', 2.0, 'max_pitch'),
    ('door_width', 0.3, 'door_width'),
])
def test_bad_configs_raise_helpful_errors(field, value, match):
  cfg = config.default_config()
  cfg[field] = value
  with pytest.raises(ValueError, match=match) as e:
    phx.Playhouse(cfg)
  assert 'config.' in str(e.value)


def test_num_objects_above_floor_spots_raises():
  cfg = config.default_config()
  cfg.max_objects, cfg.num_objects, cfg.min_rooms = 40, 17, 1
  with pytest.raises(ValueError, match='num_objects'):
    phx.Playhouse(cfg)


def test_game_stand_in_reward_and_text_flow(env, fns):
  """The env passes actions to the game module and returns its reward."""
  s = fns['reset1'](jax.random.PRNGKey(0))
  a = env.noop_action()
  a['text'] = jnp.arange(25, dtype=jnp.int32)
  s = fns['step1'](s, a)
  assert float(s.reward) == 1.0
  np.testing.assert_array_equal(np.asarray(s.game.solver_text), np.arange(25))


def test_env_keeps_a_locked_copy_of_its_config():
  """A misspelt field raises instead of reading a default, and the caller's config is untouched."""
  from playhouse_mjx import config as config_lib
  from playhouse_mjx.env import Playhouse
  cfg = config_lib.tiny_config()
  env = Playhouse(cfg)
  with pytest.raises(AttributeError):
    env.cfg.num_objekts = 3
  with pytest.raises(AttributeError):
    _ = env.cfg.num_objekts
  assert not cfg.is_locked and env.cfg is not cfg
  bad = config_lib.tiny_config()
  bad.prompts = ('go', 'fly')
  with pytest.raises(ValueError, match='prompts'):
    Playhouse(bad)
