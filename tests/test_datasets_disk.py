"""Datasets on disk: write -> read round trip, determinism, resume, errors, statistics, splits."""
import json
import os

import numpy as np
import pytest

from playhouse_mjx import specs
from playhouse_mjx.datasets import fake, features, rollout, splits, stats, writer

STEPS = 80


def _files(d, formats=writer.FILE_FORMATS):
  return sorted(n for n in os.listdir(d) if any(f'.{f}-' in n for f in formats))


def _same_shards(a, b):
  fa, fb = _files(a), _files(b)
  assert fa == fb and fa
  for n in fa:
    with open(os.path.join(a, n), 'rb') as x, open(os.path.join(b, n), 'rb') as y:
      assert x.read() == y.read(), n


@pytest.fixture(scope='module')
def ds_dir(tmp_path_factory):
  d = str(tmp_path_factory.mktemp('ds') / 'data')
  fake.write_fake_dataset(d, episodes=5, shard_size=2, episode_steps=STEPS)
  return d


def test_round_trip_equal(ds_dir):
  ro = fake.fake_rollout(STEPS, 4)
  src = writer.open_dataset(ds_dir)
  table = writer.episode_table(ds_dir)
  assert len(src) == 5 == len(table)
  for i in (0, 4):
    ep = src[i]
    eid = int(ep['episode_metadata']['episode_id'])
    assert eid == table[i]['episode_id']
    want, ok = rollout.rollout_episodes(ro, 0, [eid], env_name='fake')[0]
    assert ok
    steps = ep['steps']
    assert len(steps) == STEPS == int(ep['episode_metadata']['num_steps'])
    for t in (0, 1, 37, STEPS - 1):
      got = steps[t]
      np.testing.assert_array_equal(got['observation']['rgb'],
                                    want['steps']['observation']['rgb'][t])
      np.testing.assert_array_equal(got['observation']['text'],
                                    want['steps']['observation']['text'][t])
      for k in specs.ACTION_SPEC:
        np.testing.assert_array_equal(got['action'][k], want['steps']['action'][k][t])
      for k in features.PRIVILEGED_SPEC:
        np.testing.assert_array_equal(got['privileged'][k], want['steps']['privileged'][k][t])
      assert bool(got['is_first']) == (t == 0) and bool(got['is_last']) == (t == STEPS - 1)
      assert not bool(got['is_terminal'])
    m, w = ep['episode_metadata'], want['episode_metadata']
    np.testing.assert_array_equal(m['instr_success'], w['instr_success'])
    np.testing.assert_array_equal(m['prompt_ids'], w['prompt_ids'])
    assert [s.decode() for s in m['setter_utterances']] == list(w['setter_utterances'])
    assert m['instr_success'].all() and m['instr_success'].size == 2


def test_rlds_reward_discount_and_language_instruction(ds_dir):
  """The RLDS fields of every step: the judge's reward for the step's action (the privileged
  reward of the next step; one per judged success), discount 1, the instruction in force as text
  ('' before the first one)."""
  src = writer.open_dataset(ds_dir)
  for i in range(len(src)):
    ep = src[i]
    rows = [ep['steps'][t] for t in range(len(ep['steps']))]
    reward = np.array([r['reward'] for r in rows])
    priv = np.array([r['privileged']['reward'] for r in rows])
    assert reward.dtype == np.float32 and set(np.unique(reward)) <= {0.0, 1.0}
    np.testing.assert_array_equal(reward[:-1], priv[1:])
    assert reward.sum() == ep['episode_metadata']['instr_success'].sum() == 2
    disc = np.array([r['discount'] for r in rows])
    assert disc.dtype == np.float32 and (disc == 1).all()
    instr = [r['language_instruction'].decode() for r in rows]
    live = np.array([r['privileged']['prompt'] >= 0 for r in rows])
    assert all(s == '' for s, lv in zip(instr, live) if not lv) and not live[0]
    said = [u.decode() for u in ep['episode_metadata']['setter_utterances']]
    assert [s for j, s in enumerate(instr) if live[j] and (j == 0 or instr[j - 1] != s)] == said


def test_metadata_matches_steps(ds_dir):
  ep = writer.open_dataset(ds_dir)[1]
  m = ep['episode_metadata']
  rows = [ep['steps'][t] for t in range(len(ep['steps']))]
  noop = np.array([r['action']['text_noop'] for r in rows])
  np.testing.assert_array_equal(m['solver_utterance_steps'], np.flatnonzero(noop == 0))
  txt = np.stack([r['observation']['text'] for r in rows])
  for t in m['setter_utterance_steps']:
    assert (txt[t] != txt[t - 1]).any()
  assert all(u for u in m['setter_utterances'])  # decoded to non-empty text


def test_dropped_failed_episodes(ds_dir):
  prog = json.load(open(os.path.join(ds_dir, writer.PROGRESS)))
  ro = fake.fake_rollout(STEPS, 4)
  dropped = sum(s['dropped'] for s in prog['shards'].values())
  shard0 = prog['shards']['0']
  cands = list(range(0, max(shard0['episode_ids']) + 1))
  oks = [ok for _, ok in rollout.rollout_episodes(ro, 0, cands, env_name='fake')]
  assert [i for i, ok in zip(cands, oks) if ok][:2] == shard0['episode_ids']
  assert shard0['dropped'] == oks.count(False) and dropped >= shard0['dropped']


def test_deterministic_and_resume_after_interrupt(ds_dir, tmp_path):
  calls = []

  def crash_on_shard1(ids):
    calls.append(ids[0])
    if ids[0] >= writer.MAX_TRIES * 2:  # first candidate batch of shard 1
      raise KeyboardInterrupt

  d = str(tmp_path / 'resumed')
  with pytest.raises(KeyboardInterrupt):
    fake.write_fake_dataset(d,
                            episodes=5,
                            shard_size=2,
                            episode_steps=STEPS,
                            generate_hook=crash_on_shard1)
  assert _files(d) == sorted(writer.shard_name(0, 3, f) for f in writer.FILE_FORMATS)
  assert not os.path.exists(os.path.join(d, 'dataset_info.json'))
  with pytest.raises(writer.DatasetError, match='unfinished'):
    writer.open_dataset(d)
  open(os.path.join(d, '.' + writer.shard_name(1, 3) + '.tmp'), 'wb').write(b'half a shard')
  calls.clear()
  fake.write_fake_dataset(d,
                          episodes=5,
                          shard_size=2,
                          episode_steps=STEPS,
                          generate_hook=lambda ids: calls.append(ids[0]))
  assert min(calls) >= writer.MAX_TRIES * 2  # shard 0 was not generated again
  _same_shards(d, ds_dir)  # same bytes as the uninterrupted run
  assert len(writer.open_dataset(d)) == 5


def test_resume_after_a_crash_between_the_formats_of_a_shard(ds_dir, tmp_path, monkeypatch):
  """Killed with shard 1's ArrayRecord file renamed and its TFRecord file half written: the shard
  does not count (progress.json lists it only once both are there), and the rerun writes it again,
  every file the same bytes as an uninterrupted run."""
  real = writer.WRITERS['tfrecord']

  def crash_on_shard1(path, records):
    if '-00001-of-' in path:
      open(os.path.join(os.path.dirname(path), '.' + os.path.basename(path) + '.tmp'),
           'wb').write(b'half')
      raise KeyboardInterrupt
    real(path, records)

  d = str(tmp_path / 'crashed')
  monkeypatch.setitem(writer.WRITERS, 'tfrecord', crash_on_shard1)
  with pytest.raises(KeyboardInterrupt):
    fake.write_fake_dataset(d, episodes=5, shard_size=2, episode_steps=STEPS)
  assert writer.shard_name(1, 3) in _files(d) and writer.shard_name(1, 3,
                                                                    'tfrecord') not in _files(d)
  prog = json.load(open(os.path.join(d, writer.PROGRESS)))
  assert sorted(prog['shards']) == ['0']
  monkeypatch.setitem(writer.WRITERS, 'tfrecord', real)
  fake.write_fake_dataset(d, episodes=5, shard_size=2, episode_steps=STEPS)
  _same_shards(d, ds_dir)
  assert len(_files(d)) == 6


def test_array_record_only(ds_dir, tmp_path):
  """`file_formats=('array_record',)`: no TFRecord copy, the same ArrayRecord shards; a resume
  with other formats, and formats that leave ArrayRecord out, are refused."""
  d = str(tmp_path / 'ar')
  fake.write_fake_dataset(d,
                          episodes=5,
                          shard_size=2,
                          episode_steps=STEPS,
                          file_formats=('array_record',))
  assert _files(d) == _files(ds_dir, ('array_record',))
  for n in _files(d):
    assert open(os.path.join(d, n), 'rb').read() == open(os.path.join(ds_dir, n), 'rb').read()
  info = json.load(open(os.path.join(d, 'dataset_info.json')))
  assert info['fileFormat'] == 'array_record' and not info.get('alternativeFileFormats')
  info = json.load(open(os.path.join(ds_dir, 'dataset_info.json')))
  assert info['fileFormat'] == 'tfrecord' and info['alternativeFileFormats'] == ['array_record']
  assert len(writer.open_dataset(d)) == 5
  with pytest.raises(writer.DatasetError, match='other arguments'):
    fake.write_fake_dataset(d, episodes=5, shard_size=2, episode_steps=STEPS)
  for bad in (('tfrecord',), ('array_record', 'array_record'), ('array_record', 'parquet')):
    with pytest.raises(writer.DatasetError, match='ArrayRecord alone or with TFRecord'):
      writer.check_file_formats(bad)
  assert writer.check_file_formats(['tfrecord', 'array_record']) == writer.FILE_FORMATS


def test_bad_paths_and_versions(ds_dir, tmp_path):
  with pytest.raises(writer.DatasetError, match='does not exist'):
    writer.open_dataset(str(tmp_path / 'nope'))
  f = tmp_path / 'file'
  f.write_text('x')
  with pytest.raises(writer.DatasetError, match='is a file'):
    fake.write_fake_dataset(str(f), episodes=1)
  with pytest.raises(writer.DatasetError, match='parent directory'):
    fake.write_fake_dataset(str(tmp_path / 'a' / 'b'), episodes=1)
  other = tmp_path / 'other'
  other.mkdir()
  (other / 'x.txt').write_text('y')
  with pytest.raises(writer.DatasetError, match='not empty'):
    fake.write_fake_dataset(str(other), episodes=1)
  with pytest.raises(writer.DatasetError, match='other arguments'):
    fake.write_fake_dataset(ds_dir, episodes=7, shard_size=2, episode_steps=STEPS)
  # A dataset of another version: both the reader and a resuming writer refuse it.
  old = tmp_path / 'old'
  old.mkdir()
  for n in os.listdir(ds_dir):
    (old / n).write_bytes(open(os.path.join(ds_dir, n), 'rb').read())
  info = json.load(open(old / 'dataset_info.json'))
  info['version'] = '0.9.0'
  (old / 'dataset_info.json').write_text(json.dumps(info))
  with pytest.raises(writer.DatasetError, match='version'):
    writer.open_dataset(str(old))
  prog = json.load(open(old / writer.PROGRESS))
  prog['version'] = '0.9.0'
  (old / writer.PROGRESS).write_text(json.dumps(prog))
  with pytest.raises(writer.DatasetError, match='version'):
    fake.write_fake_dataset(str(old), episodes=5, shard_size=2, episode_steps=STEPS)
  with pytest.raises(writer.DatasetError, match='--episodes'):
    writer.write_dataset(str(tmp_path / 'z'),
                         lambda ids: [],
                         num_episodes=0,
                         shard_size=1,
                         batch_size=1,
                         args={})


def test_stats_table(ds_dir):
  t = json.load(open(os.path.join(ds_dir, 'stats.json')))
  assert t['episodes'] == 5
  assert t['hours'] == pytest.approx(5 * STEPS / 15 / 3600)
  assert t['instructions_per_episode']['mean'] == 2.0
  assert 0.3 < t['idling_proportion']['mean'] < 0.9
  assert t['setter_utterance_length']['mean'] > 0
  assert t['bytes'] == sum(
      os.path.getsize(os.path.join(ds_dir, n)) for n in _files(ds_dir, ('array_record',)))
  for f in writer.FILE_FORMATS:
    assert t['file_bytes'][f] == sum(
        os.path.getsize(os.path.join(ds_dir, n)) for n in _files(ds_dir, (f,)))
  md = open(os.path.join(ds_dir, 'stats.md')).read()
  assert 'Idling proportion' in md and '| Number of episodes | 5 |' in md
  assert stats.table([])['episodes'] == 0


def _table(n=200):
  rng = np.random.default_rng(0)
  out = []
  for i in range(n):
    drum = i % 5 == 0
    clear = i % 7 == 0
    out.append({
        'num_steps': int(rng.integers(3000, 4500)),
        'has_drum': drum,
        'prompts': ['clear' if clear else 'lift', 'go']
    })
  return out


def test_splits_nested_and_sized():
  table = _table()
  base = splits.base(table)
  assert all(not table[i]['has_drum'] and 'clear' not in table[i]['prompts'] for i in base)
  assert len(base) == sum(splits.is_base(e) for e in table)
  prev = None
  for f in splits.FRACTIONS:
    sub = splits.fraction(base, f)
    assert len(sub) == max(1, round(f * len(base)))
    assert np.isin(sub, base).all()
    if prev is not None:
      assert np.isin(prev, sub).all()  # nested
    prev = sub
  assert not np.array_equal(splits.fraction(base, 0.5, seed=1), splits.fraction(base, 0.5, seed=2))
  prev = None
  for h in (0.5, 1.0, 2.0):
    tr = splits.transfer(table, 'drum', h)
    assert all(table[i]['has_drum'] for i in tr)
    assert splits.hours(table, tr) >= h > splits.hours(table, tr) - 4500 / 15 / 3600
    if prev is not None:
      assert np.isin(prev, tr).all()
    prev = tr
  assert all('clear' in table[i]['prompts'] for i in splits.transfer(table, 'clear', 0.3))
  with pytest.raises(ValueError, match='only'):
    splits.transfer(table, 'drum', 100)
  with pytest.raises(ValueError, match='frac'):
    splits.fraction(base, 0)
  mix = splits.mixed(table, 'clear', 0.3)
  assert np.isin(base, mix).all() and len(mix) > len(base)


def test_cli(tmp_path, capsys):
  from playhouse_mjx.datasets import generate
  out = str(tmp_path / 'cli')
  argv = [
      '--out', out, '--episodes', '3', '--env', 'fake', '--shard-size', '2', '--batch', '2',
      '--episode-steps', '40', '--seed', '3', '--jax-cache', ''
  ]
  assert generate.main(argv) == 0
  printed = capsys.readouterr().out
  assert 'Idling proportion' in printed and 'play-hours per wall-hour' in printed
  assert len(writer.open_dataset(out)) == 3
  assert int(writer.open_dataset(out)[0]['episode_metadata']['seed']) == 3
  before = open(os.path.join(out, writer.shard_name(1, 2)), 'rb').read()
  assert generate.main(argv) == 0  # complete already: nothing regenerated
  assert open(os.path.join(out, writer.shard_name(1, 2)), 'rb').read() == before
  assert generate.main(argv[:3] + ['4'] + argv[4:]) == 2  # other arguments than on disk
  assert 'other arguments' in capsys.readouterr().err
  assert generate.main(['--out', out, '--episodes', '0', '--env', 'fake']) == 2
  assert generate.main(argv[:1] + [str(tmp_path / 'y')] + argv[2:] +
                       ['--file-formats', 'tfrecord']) == 2
  assert 'ArrayRecord alone or with TFRecord' in capsys.readouterr().err
  assert generate.main(
      ['--out',
       str(tmp_path / 'x'), '--episodes', '1', '--env', 'fake', '--episode-steps', '4']) == 2
