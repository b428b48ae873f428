"""One live game: roles, the conversation, interactions and judgements, and the 15 Hz step body.

`Session.tick()` advances the env by one step (1/15 s of game time) with the action of whoever
plays the solver (a human's controls, the expert or an agent), records the RLDS step, turns new
utterances into conversation lines and returns the first-person frame. The device work of a step
is one jitted call (`Backend.tick`) and one device->host copy of its record; everything else
here reads that host copy (`self.host`). Inputs arrive from the server's event loop
(`controls`, `say`, `judge`, ...) under a lock; `tick` runs in a worker thread. `phase_ms`
accumulates where the tick's time goes (benchmarks/play_loop.py prints it).

Roles: the human setter exists in mode 'setter' (the scripted setter is then silent and the
human's words, grounded for the expert, become the instruction); the human solver exists while a
client holds the solver role (in mode 'solver' the game waits for one; in mode 'setter' a second
client may take over the solver from the automatic one). Episodes are saved when they end, when
a human asks, and when every client has gone (a dropped connection keeps what was recorded).
"""
from __future__ import annotations

import concurrent.futures
import logging
import queue
import threading
import time

import jax
import numpy as np

from experiments.play_app import backend as backend_lib
from experiments.play_app import controls as controls_lib
from experiments.play_app import grounding
from experiments.play_app import textio
from playhouse_mjx import specs

log = logging.getLogger('play')
MODES = ('setter', 'solver')
ROLES = ('setter', 'solver', 'watch')


def _decode(ids) -> str:
  from playhouse_mjx.datasets import text as text_lib  # pylint: disable=g-import-not-at-top
  return text_lib.decode(np.asarray(ids))


class Session:
  """See module doc. `events` is a list the server drains after each tick (JSON-able dicts)."""

  def __init__(self, backend, mode: str, recorder, seed: int = 0):
    if mode not in MODES:
      raise ValueError(f'--mode {mode!r}: choose one of {", ".join(MODES)}')
    self.backend, self.mode, self.rec, self.seed = backend, mode, recorder, int(seed)
    self.lock = threading.Lock()
    self.clients = {r: 0 for r in ROLES}
    self.ctrl: dict = {}
    self.pending_setter: list[str] = []
    self.pending_solver: list[str] = []
    self.pending_judgements: list[dict] = []
    self.save_requested = False
    self.events: list[dict] = []
    self.conversation: list[dict] = []
    self.interactions: list[dict] = []
    self.episode = -1
    self.state = None
    self.key = jax.random.PRNGKey(self.seed)
    self.ready = False
    self.steps_done = 0
    self.scarry = None  # the automatic solver's carry (expert state / agent carry and queue)
    self.host: dict = {}  # host copy of the latest step: rgb, text, reward, done, t, held, view
    self.phase_ms: dict[str, float] = {}
    self._noop = backend_lib.as_action(specs.noop_action())
    # Episodes are serialised and written in their own thread (seconds for a long one).
    self.writer = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix='play-save')
    self.saves: list[concurrent.futures.Future] = []
    self.saved: queue.SimpleQueue = queue.SimpleQueue()  # (episode, why, path, error), to report

  # --- roles and inputs (event-loop thread) ---------------------------------------------------
  @property
  def human_setter(self) -> bool:
    return self.mode == 'setter'

  @property
  def human_solver(self) -> bool:
    return self.clients['solver'] > 0 or self.backend.solver is None

  def join(self, role: str) -> str:
    role = role if role in ROLES else ('setter' if self.mode == 'setter' else 'solver')
    with self.lock:
      self.clients[role] += 1
    return role

  def leave(self, role: str) -> None:
    with self.lock:
      self.clients[role] = max(0, self.clients[role] - 1)
      if role == 'solver' and self.clients['solver'] == 0:
        self.ctrl = {}
      if not any(self.clients.values()):
        self.save_requested = True

  def should_run(self) -> bool:
    """Play only while the humans the mode needs are there."""
    if not self.ready:
      return False
    if self.mode == 'setter':
      return self.clients['setter'] > 0
    return self.clients['solver'] > 0

  def set_controls(self, ctrl: dict) -> None:
    with self.lock:
      self.ctrl = ctrl if isinstance(ctrl, dict) else {}

  def say(self, role: str, text: str) -> None:
    if not isinstance(text, str):  # (the server refuses these first: messages.py)
      log.warning('say: refused a %s from the %s (not a string)', type(text).__name__, role)
      return
    text = text[:10 * textio.MAX_CHARS]
    if not text.strip():
      return
    with self.lock:
      if role == 'setter' and self.human_setter:
        self.pending_setter.append(text)
      elif role == 'solver':
        self.pending_solver.append(text)
      else:
        self._event({'type': 'notice', 'text': f'the {role} role cannot speak in {self.mode} mode'})

  def judge(self, verdict: str, interaction: int | None = None) -> None:
    if verdict not in ('success', 'failure'):
      return
    with self.lock:
      self.pending_judgements.append({'verdict': verdict, 'id': interaction})

  def request_save(self) -> None:
    with self.lock:
      self.save_requested = True

  def _event(self, ev: dict) -> None:
    self.events.append(ev)

  def _line(self, who: str, text: str, note: str = '') -> None:
    line = {
        'type': 'line',
        'who': who,
        'text': text,
        'note': note,
        'step': self._t(),
        'episode': self.episode
    }
    self.conversation.append(line)
    self._event(line)

  def _t(self) -> int:
    return int(self.host.get('t', 0))

  def phase(self, name: str, t0: float) -> float:
    t1 = time.perf_counter()
    self.phase_ms[name] = self.phase_ms.get(name, 0.0) + 1000.0 * (t1 - t0)
    return t1

  # --- the game (worker thread) ----------------------------------------------------------------
  def start(self) -> dict:
    """Compile (once) and start the first episode; returns the compile times."""
    times = self.backend.warmup(self.human_setter)
    self._new_episode()
    self.ready = True
    return times

  def _new_episode(self) -> None:
    self.episode += 1
    self.key, k = jax.random.split(self.key)
    self.episode_key = k
    self.state = self.backend.reset(jax.random.fold_in(jax.random.PRNGKey(self.seed), self.episode))
    if self.human_setter:  # the human speaks first: silence the scripted setter's opening line
      none = grounding.Grounded(-1, [-1] * 4, -1, [-1] * 4, 'other', '')
      self.state = self.backend.set_instruction(self.state,
                                                np.zeros((specs.SETTER_TEXT_LEN,), np.int32),
                                                none,
                                                new=False)
    self.scarry = self.backend.init_solver_carry(self.state)
    st = self.state
    self.host = {
        'rgb': np.asarray(st.obs['rgb']),
        'text': np.asarray(st.obs['text']),
        'reward': np.float32(0),
        'done': np.bool_(False),
        't': np.asarray(st.t),
        'held': np.asarray(st.solver.held),
        'view': None
    }
    self.prev_setter_text = np.zeros((specs.SETTER_TEXT_LEN,), np.int32)
    self._line('system', f'episode {self.episode} starts', '')

  def _save_episode(self, why: str) -> None:
    """Hand the episode to the writer thread; `_report_saves` tells the clients when it is on disk."""
    taken = self.rec.take_episode()
    if taken is None:
      return
    ep, t = self.episode, self._t()

    def write():
      try:
        path = self.rec.write_episode(*taken, seed=self.seed, env_name=self.backend.env_name)
      except Exception as e:  # pylint: disable=broad-except
        log.exception('saving episode %d failed', ep)
        self.saved.put((ep, t, why, None, f'{type(e).__name__}: {e}'))
        raise
      self.saved.put((ep, t, why, path, None))

    self.saves = [f for f in self.saves if not f.done()] + [self.writer.submit(write)]

  def _report_saves(self) -> None:
    """Events and conversation lines for the episodes written since the last tick."""
    while not self.saved.empty():
      ep, t, why, path, err = self.saved.get()
      if err:
        self._event({'type': 'notice', 'text': f'episode {ep} could not be saved: {err}'})
        continue
      self._event({'type': 'saved', 'path': path, 'why': why, 'episode': ep})
      line = {
          'type': 'line',
          'who': 'system',
          'text': f'episode {ep} saved ({why})',
          'note': path,
          'step': t,
          'episode': ep
      }
      self.conversation.append(line)
      self._event(line)

  def flush(self) -> None:
    """Wait until every ended episode is on disk (tests, shutdown)."""
    for f in self.saves:
      f.exception()
    self.saves = []
    self._report_saves()

  def _apply_setter_text(self, text: str) -> None:
    enc = textio.encode(text, specs.SETTER_TEXT_LEN)
    if not enc.kept:
      self._event({'type': 'notice', 'text': 'nothing to say: ' + (enc.notice or 'empty message')})
      return
    facts = grounding.scene_facts(self.state) if not self.backend.is_fake else None
    g = grounding.ground(enc.kept, facts)
    self.state = self.backend.set_instruction(self.state, enc.ids, g)
    self.prev_setter_text = enc.ids
    note = '; '.join(
        x for x in (enc.notice, g.note if self.backend.solver_name == 'expert' else '') if x)
    self.interactions.append({
        'id': len(self.interactions),
        'episode': self.episode,
        'episode_id': self.rec.episode_index,
        'text': enc.kept,
        'typed': text[:textio.MAX_CHARS],
        'kind': g.kind,
        'prompt': g.prompt,
        'args': g.args,
        'note': note,
        'step': self._t(),
        'solver_said': [],
        'scripted_success': False,
        'human': None
    })
    self._line('setter', enc.kept, note)
    self._event({'type': 'interaction', 'id': len(self.interactions) - 1, 'kind': g.kind})
    if enc.notice:
      self._event({'type': 'notice', 'text': enc.notice})

  def _apply_judgement(self, j: dict) -> None:
    open_ = [x for x in self.interactions if x['human'] is None]
    target = None
    if j['id'] is not None:
      target = next((x for x in open_ if x['id'] == j['id']), None)
    elif open_:
      target = open_[-1]
    if target is None:
      self._event({'type': 'notice', 'text': 'nothing to judge yet: type an instruction first'})
      return
    target['human'] = j['verdict']
    row = dict(target,
               session=self.rec.session_id,
               judged_step=self._t(),
               solver=self.backend.solver_name,
               env=self.backend.env_name,
               mode=self.mode,
               time=time.time())
    self.rec.add_judgement(row)
    self._event({'type': 'judged', 'id': target['id'], 'verdict': j['verdict']})
    self._line('system', f'marked {j["verdict"]}: "{target["text"]}"', '')

  def tick(self):
    """One env step (see module doc); returns the new first-person frame u8[72, 96, 3] (or None)."""
    t0 = time.perf_counter()
    with self.lock:
      ctrl = dict(self.ctrl)
      setter_texts, self.pending_setter = self.pending_setter, []
      solver_texts, self.pending_solver = self.pending_solver, []
      judgements, self.pending_judgements = self.pending_judgements, []
      save, self.save_requested = self.save_requested, False
      human_solver = self.human_solver
    self._report_saves()
    for text in setter_texts[-1:]:  # several in one tick: the last one is the instruction
      self._apply_setter_text(text)
    for j in judgements:
      self._apply_judgement(j)
    if save and self.rec.num_steps:
      self._save_episode('requested' if any(self.clients.values()) else 'all clients left')
      self._new_episode()
      return None
    self.key, k = jax.random.split(self.key)
    action = self._noop
    if human_solver:
      ids = None
      if solver_texts:
        enc = textio.encode(solver_texts[-1], specs.SOLVER_TEXT_LEN)
        ids = enc.ids
        if enc.notice:
          self._event({'type': 'notice', 'text': enc.notice})
      action = backend_lib.as_action(controls_lib.action_from_controls(ctrl, ids))
    t0 = self.phase('host_in', t0)
    self.state, self.scarry, record = self.backend.tick(self.backend.solver_aux(),
                                                        self.state,
                                                        self.scarry,
                                                        k,
                                                        action,
                                                        np.asarray(human_solver),
                                                        human_setter=self.human_setter)
    t0 = self.phase('dispatch', t0)
    record = jax.device_get(record)  # waits for the step: the device time lands here
    t0 = self.phase('device', t0)
    self.rec.add_record(record)
    self.host = record['next']
    self.steps_done += 1
    self._conversation_updates(record['action'], self.host)
    t0 = self.phase('host_out', t0)
    if bool(self.host['done']):
      self._save_episode('time limit')
      self._new_episode()
      self.phase('episode_end', t0)
    return self.host['rgb']

  def _conversation_updates(self, action, nxt: dict) -> None:
    """New lines from one step's host record (`action` and `nxt` hold numpy arrays)."""
    if int(action['text_noop']) == 0 and np.any(action['text'] != 0):
      said = _decode(action['text'])
      self._line('solver', said)
      if self.interactions and self.interactions[-1]['episode'] == self.episode:
        self.interactions[-1]['solver_said'].append(said)
    text = nxt['text']
    if not self.human_setter and np.any(text != self.prev_setter_text) and np.any(text != 0):
      self._line('setter', _decode(text), 'scripted setter')
    self.prev_setter_text = text
    if float(nxt['reward']) > 0:  # the scripted judge's success step (both modes)
      self._line('system', 'scripted judge: success', '')
      if self.human_setter and self.interactions and self.interactions[-1][
          'episode'] == self.episode:
        self.interactions[-1]['scripted_success'] = True

  def status(self) -> dict:
    return {
        'type': 'status',
        'ready': self.ready,
        'mode': self.mode,
        'episode': self.episode,
        'step': self._t(),
        'episode_steps': int(self.backend.cfg.episode_steps),
        'solver': 'human' if self.human_solver else self.backend.solver_name,
        'clients': dict(self.clients),
        'env': self.backend.env_name,
        'holding': int(self.host.get('held', -1)) >= 0,
        'open_interactions': [x['id'] for x in self.interactions if x['human'] is None],
        'recorded_steps': self.rec.num_steps
    }

  def close(self) -> None:
    """Save whatever is buffered and wait for the writes (server shutdown)."""
    if self.ready:
      self._save_episode('server stopped')
    self.flush()  # (the writer thread stays: a session may be started again, as benchmarks do)
