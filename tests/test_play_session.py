"""The play app without a browser: session flows on the fake env, text, controls, grounding, Wilson.

Everything runs on the dataset tests' fake env/expert (compiles in seconds); the grounder is tested
on `tests/fake_state.py` houses.
"""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

from experiments.play_app import backend as backend_lib
from experiments.play_app import controls, grounding, recorder, session as session_lib, textio
from playhouse_mjx import specs


@pytest.fixture(scope='module')
def fake_backend():
  b = backend_lib.Backend('fake', 'expert')
  b.warmup(human_setter=True)
  b.warmup(human_setter=False)
  return b


def _session(backend, tmp_path, mode='setter'):
  rec = recorder.SessionRecorder(str(tmp_path), 'sess', {'mode': mode})
  s = session_lib.Session(backend, mode, rec, seed=3)
  s.start()
  return s, rec


def test_setter_flow_records_episode_and_judgement(fake_backend, tmp_path):
  s, rec = _session(fake_backend, tmp_path)
  role = s.join('setter')
  assert role == 'setter' and s.should_run()
  for _ in range(3):
    s.tick()
  s.say('setter', 'Lift the red duck')
  for _ in range(20):
    s.tick()
  # The human's words are the observation text from then on, and stay (sticky).
  want = textio.encode('lift the red duck', specs.SETTER_TEXT_LEN).ids
  np.testing.assert_array_equal(np.asarray(s.state.obs['text']), want)
  assert [x['who'] for x in s.conversation if x['who'] == 'setter'] == ['setter']
  s.judge('failure')
  s.judge('bogus')  # ignored
  s.tick()
  rows = [json.loads(l) for l in open(os.path.join(rec.dir, recorder.JUDGEMENTS))]
  assert len(rows) == 1 and rows[0]['human'] == 'failure' and rows[0]['kind'] == 'lift'
  assert rows[0]['step'] == 3 and rows[0]['judged_step'] >= 23
  # Leaving (a dropped connection) saves what was recorded.
  n = rec.num_steps
  s.leave('setter')
  assert not s.should_run()
  s.tick()
  s.flush()  # episodes are written in a thread (off the 15 Hz loop)
  assert any(e['type'] == 'saved' for e in s.events)
  from playhouse_mjx.datasets import writer
  ds = writer.open_dataset(os.path.join(rec.dir, recorder.EPISODES))
  assert len(ds) == 1 and len(ds[0]['steps']) == n == 24
  from playhouse_mjx.datasets import loader  # the training loader reads human sessions too
  batch = next(loader.Loader(os.path.join(rec.dir, recorder.EPISODES), batch_size=1, seq_len=2))
  assert batch['mask'].shape == (1, 2) and batch['mask'].any()
  meta = ds[0]['episode_metadata']
  assert 'lift the red duck' in [
      str(u, 'utf-8') if isinstance(u, bytes) else str(u) for u in meta['setter_utterances']
  ]


def test_solver_mode_human_controls_and_speech(fake_backend, tmp_path):
  s, rec = _session(fake_backend, tmp_path, mode='solver')
  assert not s.should_run()  # waits for a human solver
  s.join('solver')
  assert s.should_run() and s.human_solver
  s.set_controls({'move': [0, 1], 'look': [0.5, 0], 'grab': True})
  s.say('solver', 'it is ' + 'red ' * 40)  # overlong: cut to 25 tokens with a notice
  s.tick()
  a = rec.steps[-1]['action']
  assert a['move'].tolist() == [specs.MOVE_STILL, specs.MOVE_BINS - 1]
  assert a['look'][0] == round(0.75 * (specs.LOOK_BINS - 1)) and a['grab'] == 1
  assert a['text_noop'] == 0 and (a['text'] != 0).sum() == specs.SOLVER_TEXT_LEN
  assert any('only the first 25' in e.get('text', '') for e in s.events)
  s.tick()
  assert rec.steps[-1]['action']['text_noop'] == 1  # said once, not repeated
  s.say('setter', 'hello')  # no human setter in solver mode: a notice, not an instruction
  assert any('cannot speak' in e.get('text', '') for e in s.events)


def test_two_roles_one_game(fake_backend, tmp_path):
  s, rec = _session(fake_backend, tmp_path, mode='setter')
  s.join('setter')
  s.tick()
  assert rec.steps[-1]['action']['move_noop'] in (0, 1)  # the fake expert acted
  assert not s.human_solver
  compiled = fake_backend.tick._cache_size()
  s.join('solver')  # a second client takes over the solver
  s.set_controls({'move': [1, 0]})
  s.say('setter', 'go to the kitchen')
  s.tick()
  assert s.human_solver and rec.steps[-1]['action']['move'][0] == specs.MOVE_BINS - 1
  assert fake_backend.tick._cache_size() == compiled  # compiled once, at start
  s.leave('solver')
  s.tick()
  assert not s.human_solver


def test_app_refuses_malformed_messages(fake_backend, tmp_path):
  """Malformed messages are refused with a reason and reach nothing; well-formed ones do."""
  from experiments.play_app import server
  s, _ = _session(fake_backend, tmp_path)
  app = server.App(s, str(tmp_path))
  for bad in ('not json', '[1, 2]', '{"type": "controls", "move": "x"}', '{"type": "say"}',
              '{"type": "say", "text": 123}', '{"type": "judge", "verdict": 3}', '{"type": 7}',
              'null', b'{"type": "save"}'):
    assert app.handle('setter', bad) and app.handle('solver', bad), bad
  s.join('setter')
  s.tick()
  assert s.ctrl == {} and not s.save_requested
  assert [x for x in s.conversation if x['who'] == 'setter'] == [] and s.interactions == []
  assert app.handle('solver', '{"type": "controls", "move": [1, 0], "grab": true}') is None
  assert app.handle('setter', '{"type": "say", "text": "lift the red duck"}') is None
  s.tick()
  assert s.ctrl == {'move': [1, 0], 'grab': True}
  assert [x['text'] for x in s.conversation if x['who'] == 'setter'] == ['lift the red duck']
  s.say('setter', 123)  # the session refuses a non-string too
  assert s.pending_setter == []


def test_controls_quantise_and_never_fail():
  a = controls.action_from_controls({
      'move': [-1, 1],
      'look': [1, -1],
      'rotate': [1, 0, -1],
      'push_pull': -1,
      'grab': 1
  })
  assert a['move'].tolist() == [0, 100] and a['look'].tolist() == [50, 0]
  assert a['rotate'].tolist() == [26, 13, 0] and int(a['push_pull']) == 0 and int(a['grab']) == 1
  b = controls.action_from_controls({'move': [float('nan'), 7], 'look': None, 'rotate': 'abc'})
  assert b['move'].tolist() == [50, 100] and b['look'].tolist() == [25, 25]
  assert int(b['text_noop']) == 1 and int(b['move_noop']) == 0
  for k, (shape, n) in specs.ACTION_SPEC.items():
    assert b[k].shape == shape and (0 <= b[k]).all() and (b[k] < n).all()


def test_text_unknown_and_overlong():
  e = textio.encode('put the flurbzog on the table ☃', specs.SETTER_TEXT_LEN)
  assert e.ids.dtype == np.int32 and e.ids.shape == (32,) and (e.ids > 0).sum() > 6
  assert 'flurbzog' in e.kept and 'not in the vocabulary' in e.notice
  long = textio.encode('x' * 5000, 25)
  assert (long.ids > 0).all() and 'characters' in long.notice and 'only the first 25' in long.notice
  assert textio.encode('   \n\t ', 32).kept == ''


def test_grounding_on_fake_houses():
  import fake_state
  from playhouse_mjx.language import names, prompts
  s = fake_state.fake_state(1)
  f = grounding.scene_facts(s)
  o = int(np.flatnonzero(f['active'])[0])
  cat, col = names.OBJECT_NAMES[f['cat'][o]], names.COLOUR_NAMES[f['col'][o]]
  g = grounding.ground(f'What colour is the {col} {cat}?', f)
  assert g.kind == 'color' and f['cat'][g.args[0]] == f['cat'][o] and f['col'][
      g.args[0]] == f['col'][o]
  assert prompts.ANSWERS[g.answer] == ('colour', int(f['col'][g.args[0]]))
  fk = names.FURNITURE_NAMES[f['furn_kind'][0]]
  g = grounding.ground(f'please put the {col} {cat} on the {fk}', f)
  assert g.kind == 'position' and g.args[3] == 0 and f['furn_kind'][g.args[2]] == f['furn_kind'][0]
  n = int((f['active'] & (f['cat'] == f['cat'][o])).sum())
  g = grounding.ground(f'how many {prompts.plural(cat)} are there?', f)
  assert prompts.ANSWERS[g.answer] == ('number', n)
  g = grounding.ground('dance a little', f)
  assert g.prompt == -1 and g.kind == 'other' and g.note
  g = grounding.ground('lift the zebra', f)
  assert g.prompt == -1 and g.kind == 'lift'
  assert grounding.ground('lift the duck', None).prompt == -1  # no house facts (fake env)


def test_wilson_and_summary(tmp_path):
  lo, hi = recorder.wilson(8, 10)
  assert abs(lo - 0.4902) < 1e-3 and abs(hi - 0.9433) < 1e-3
  assert recorder.wilson(0, 0) == (0.0, 1.0)
  rec = recorder.SessionRecorder(str(tmp_path), 's1', {})
  for i, v in enumerate(['success', 'success', 'failure', None]):
    rec.add_judgement({'kind': 'lift' if i < 3 else 'go', 'human': v, 'scripted_success': True})
  with open(os.path.join(rec.dir, recorder.JUDGEMENTS), 'a') as fh:
    fh.write('{"cut by a cra')  # a torn last line is skipped
  summ = recorder.summarize(str(tmp_path))
  rows = {r['kind']: r for r in summ['rows']}
  assert set(rows) == {'lift', 'all'} and rows['lift']['n'] == 3 and rows['lift']['success'] == 2
  assert rows['lift']['scripted_agree'] == 2
  assert (rows['lift']['lo'], rows['lift']['hi']) == recorder.wilson(2, 3)


def test_bad_choices_name_the_option():
  with pytest.raises(backend_lib.PlayError, match='--env'):
    backend_lib.make_env('huge')
  with pytest.raises(backend_lib.PlayError, match='--checkpoint'):
    backend_lib.AgentSolver('/nonexistent/dir')
  with pytest.raises(ValueError, match='--mode'):
    session_lib.Session(None, 'referee', None)


# --- the fused live tick: same game as the per-call path, one jitted call ---------------------------


def _random_agent():
  """A tiny MIA agent with random weights (shapes from eval_shape: no slow init)."""
  from experiments.configs import mia
  from mia_jax.train_step import init_params
  import jax
  c = mia.get_config('tiny')
  shapes = jax.eval_shape(lambda k: init_params(c, k), jax.random.PRNGKey(0))
  rng = np.random.default_rng(0)
  params = jax.tree.map(lambda s: (0.05 * rng.standard_normal(s.shape)).astype(s.dtype), shapes)
  params = jax.device_put(params, jax.devices()[0])  # committed, as a restored checkpoint is
  return backend_lib.AgentSolver.from_params(c, params)


def _reference(backend, state, key, n, human_ticks, ctrl, human_setter, said):
  """The per-call path: the solver's own act, as_action, the jitted step, the host recorder."""
  import jax
  backend.solver.reset(state)
  rows = []
  for i in range(n):
    if i in said:
      enc = textio.encode(said[i], specs.SETTER_TEXT_LEN)
      state = backend.set_instruction(state, enc.ids, grounding.ground(enc.kept, None))
    key, k = jax.random.split(key)
    if i in human_ticks:
      a = backend_lib.as_action(controls.action_from_controls(ctrl))
    else:
      a = backend_lib.as_action(backend.solver.act(state, k))
    step = backend.step_human_setter if human_setter else backend.step
    nxt = step(state, a)
    rows.append(recorder.step_record(state, a, nxt))
    state = nxt
  return rows


@pytest.mark.parametrize('solver,mode', [('expert', 'setter'), ('agent', 'setter'),
                                         ('expert', 'solver')])
def test_fused_tick_is_the_per_call_game(tmp_path, solver, mode):
  """Session.tick (one fused jitted call) records exactly what the per-call path does, with a
  human taking the solver over mid-way (mid-macro for the agent) and handing it back; in setter
  mode the human setter also speaks (env step + judge), in solver mode the scripted setter does."""
  import jax
  b = backend_lib.Backend('fake', solver, agent=_random_agent() if solver == 'agent' else None)
  s, rec = _session(b, tmp_path, mode)
  s.join('setter' if mode == 'setter' else 'watch')
  s0, key0 = s.state, s.key
  n, human = 30, set(range(5, 12))
  said = {15: 'lift the red duck'} if mode == 'setter' else {}
  ctrl = {'move': [0.5, 1], 'look': [-0.3, 0.2], 'grab': True}
  for i in range(n):
    if i == min(human):
      s.join('solver')
      s.set_controls(ctrl)
    if i == max(human) + 1:
      s.leave('solver')
    if i in said:
      s.say('setter', said[i])
    s.tick()
  want = _reference(b, s0, key0, n, human, ctrl, mode == 'setter', said)
  assert len(rec.steps) == n
  for i, (got, ref) in enumerate(zip(rec.steps, want)):
    flat_g, flat_r = jax.tree_util.tree_leaves_with_path(got), jax.tree_util.tree_leaves_with_path(
        ref)
    assert [p for p, _ in flat_g] == [p for p, _ in flat_r]
    for (path, x), (_, y) in zip(flat_g, flat_r):
      assert x.dtype == y.dtype and x.shape == y.shape, (i, path)
      np.testing.assert_array_equal(x, y, err_msg=f'step {i} {jax.tree_util.keystr(path)}')
  moves = {tuple(r['action']['move']) for r in want if r['action']['move_noop'] == 0}
  assert len(moves) > 2  # the solver really acted (not a constant no-op)
  # One compile for automatic and human ticks alike, typed instructions included (committed
  # params, as restored checkpoints are, once made every later tick a new signature).
  assert b.tick._cache_size() == 1


def test_view_process_renders_and_falls_back(tmp_path):
  """The third-person view from its child process; a broken child falls back to this process."""
  import io
  from PIL import Image
  from experiments.play_app import viewer
  b = backend_lib.Backend('fake',
                          'expert',
                          third_person_size=(144, 192),
                          third_person_worker='process')
  try:
    s, _ = _session(b, tmp_path)
    assert b.view is not None
    img = Image.open(io.BytesIO(b.third_person_jpeg(s.state)))
    assert img.size == (192, 144)
    b.view.close()
    b.view = viewer.ViewProcess('no-such-env', None, (144, 192))  # its child fails at start
    img = Image.open(io.BytesIO(b.third_person_jpeg(s.state)))
    assert img.size == (192, 144) and b.view is None and b.third_person_worker == 'thread'
  finally:
    b.close()


def test_loop_says_when_it_is_slower_than_real_time(fake_backend, tmp_path):
  """A tick slower than 1/15 s: the status says realtime false and gives the achieved rate."""
  import asyncio
  import time as time_lib
  from experiments.play_app import server
  s, _ = _session(fake_backend, tmp_path)
  s.join('setter')
  tick = s.tick
  s.tick = lambda: (time_lib.sleep(0.15), tick())[1]

  async def run():
    app = server.App(s, str(tmp_path), hz=15.0)
    assert app.lead_s() == 0.0  # the expert: no lead
    task = asyncio.get_running_loop().create_task(app.run())
    await asyncio.sleep(3.5)
    task.cancel()
    return app.status()

  st = asyncio.run(run())
  assert st['realtime'] is False and 3 <= st['rate_hz'] <= 8 and st['tick_ms'] >= 150, st


def test_agent_runs_ahead_of_the_page_only_without_a_human_solver(tmp_path):
  from experiments.play_app import server
  b = backend_lib.Backend('fake', 'agent', agent=_random_agent())
  s = session_lib.Session(b, 'setter', recorder.SessionRecorder(str(tmp_path), 's', {}), seed=0)
  app = server.App(s, str(tmp_path), hz=15.0)
  assert abs(app.lead_s() - 7 / 15) < 1e-9
  s.join('solver')
  assert app.lead_s() == 0.0
