"""The play app without a browser: session flows on the fake env, text, controls, grounding, Wilson.

Everything runs on the dataset tests' fake env/expert (compiles in seconds); the grounder is tested
on `language.fake_state` houses.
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
  from playhouse_mjx.datasets import writer
  ds = writer.open_dataset(os.path.join(rec.dir, recorder.EPISODES))
  assert len(ds) == 1 and len(ds[0]['steps']) == n == 24
  from playhouse_mjx.datasets import loader  # the training loader reads human sessions too
  batch = next(loader.Loader(os.path.join(rec.dir, recorder.EPISODES), batch_size=1, seq_len=2))
  assert batch['mask'].shape == (1, 2) and batch['mask'].any()
  meta = ds[0]['episode_metadata']
  assert 'lift the red duck' in [str(u, 'utf-8') if isinstance(u, bytes) else str(u)
                                 for u in meta['setter_utterances']]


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
  compiled = fake_backend.step_human_setter._cache_size()
  s.join('solver')  # a second client takes over the solver
  s.set_controls({'move': [1, 0]})
  s.say('setter', 'go to the kitchen')
  s.tick()
  assert s.human_solver and rec.steps[-1]['action']['move'][0] == specs.MOVE_BINS - 1
  assert fake_backend.step_human_setter._cache_size() == compiled  # compiled once, at start
  s.leave('solver')
  s.tick()
  assert not s.human_solver


def test_app_ignores_malformed_messages(fake_backend, tmp_path):
  from experiments.play_app import server
  s, _ = _session(fake_backend, tmp_path)
  app = server.App(s, str(tmp_path))
  for bad in ('not json', '[1, 2]', '{"type": "controls", "move": "x"}', '{"type": "say"}',
              '{"type": "judge", "verdict": 3}', '{"type": 7}', 'null'):
    app.handle('setter', bad)
    app.handle('solver', bad)
  s.join('setter')
  s.tick()
  assert s.ctrl == {'type': 'controls', 'move': 'x'}  # stored, and quantised as "still":
  assert controls.action_from_controls(s.ctrl)['move'].tolist() == [specs.MOVE_STILL] * 2


def test_controls_quantise_and_never_fail():
  a = controls.action_from_controls({'move': [-1, 1], 'look': [1, -1], 'rotate': [1, 0, -1],
                                     'push_pull': -1, 'grab': 1})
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
  from playhouse_mjx.language import fake_state, names, prompts
  s = fake_state.fake_state(1)
  f = grounding.scene_facts(s)
  o = int(np.flatnonzero(f['active'])[0])
  cat, col = names.OBJECT_NAMES[f['cat'][o]], names.COLOUR_NAMES[f['col'][o]]
  g = grounding.ground(f'What colour is the {col} {cat}?', f)
  assert g.kind == 'color' and f['cat'][g.args[0]] == f['cat'][o] and f['col'][g.args[0]] == f['col'][o]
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
