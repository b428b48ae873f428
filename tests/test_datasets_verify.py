"""Damaged data sets: found before training (which shard, why, the mend), and mended to the same
bytes by writing just the damaged shards again."""
import os
import shutil

import pytest

from experiments import common
from experiments import generate as generate_stage
from experiments import train as train_stage
from experiments.configs import mia
from playhouse_mjx.datasets import fake, verify, writer

STEPS = 80


def _shard(d, j, n=3):
  return os.path.join(d, writer.shard_name(j, n))


def _damage(d):
  """Shard 1: 64 bytes overwritten mid-file (a checksum catches it); shard 2: cut to half."""
  with open(_shard(d, 1), 'r+b') as f:
    f.seek(os.path.getsize(_shard(d, 1)) // 2)
    f.write(b'\0' * 64)
  with open(_shard(d, 2), 'r+b') as f:
    f.truncate(os.path.getsize(_shard(d, 2)) // 2)


@pytest.fixture(scope='module')
def pristine(tmp_path_factory):
  d = str(tmp_path_factory.mktemp('verify') / 'pristine')
  fake.write_fake_dataset(d, episodes=5, shard_size=2, episode_steps=STEPS)
  return d


def test_check_names_each_damaged_shard_and_a_mend_restores_the_same_bytes(pristine, tmp_path):
  d = str(tmp_path / 'set')
  shutil.copytree(pristine, d)
  assert verify.check(d) == []
  _damage(d)
  found = {x['shard']: x['reason'] for x in verify.check(d)}
  assert set(found) == {1, 2}
  assert found[1].startswith('corrupted (') and 'bytes' in found[2] and 'written' in found[2]
  assert [x['shard'] for x in verify.check(d, read=False)] == [2]  # sizes only: the cut one
  aside = verify.set_aside(d, verify.check(d))
  assert sorted(os.listdir(aside)) == [writer.shard_name(1, 3), writer.shard_name(2, 3)]
  with pytest.raises(writer.DatasetError, match='unfinished'):
    writer.open_dataset(d)  # no longer reads as finished
  rewritten = []
  fake.write_fake_dataset(d,
                          episodes=5,
                          shard_size=2,
                          episode_steps=STEPS,
                          generate_hook=lambda ids: rewritten.append(ids[0]))
  assert min(rewritten) >= 2 * writer.MAX_TRIES  # shard 0 was not written again
  assert verify.check(d) == []
  for j in range(3):
    with open(_shard(d, j), 'rb') as a, open(_shard(pristine, j), 'rb') as b:
      assert a.read() == b.read(), j
  assert len(writer.open_dataset(d)) == 5


def test_a_damaged_tfrecord_copy_is_found_and_mended(pristine, tmp_path):
  """The TFRecord copy's checksums are read too: a damaged one is named, set aside and written
  again, the same bytes."""
  d = str(tmp_path / 'set')
  shutil.copytree(pristine, d)
  path = os.path.join(d, writer.shard_name(0, 3, 'tfrecord'))
  with open(path, 'r+b') as f:
    f.seek(os.path.getsize(path) // 2)
    f.write(b'\0' * 64)
  found = verify.check(d)
  assert [(x['shard'], x['path']) for x in found] == [(0, path)]
  assert found[0]['reason'] == 'corrupted (record 0: data checksum mismatch)'
  assert verify.check(d, read=False) == []  # same size: only a read finds it
  verify.set_aside(d, found)
  fake.write_fake_dataset(d, episodes=5, shard_size=2, episode_steps=STEPS)
  assert verify.check(d) == []
  assert open(path, 'rb').read() == open(os.path.join(pristine, os.path.basename(path)),
                                         'rb').read()


def _run_with_sets(tmp_path, pristine):
  w = str(tmp_path / 'run')
  cfg = mia.get_config('tiny')
  cfg.data.dir = str(tmp_path / 'data')
  cfg = common.resolve_config(cfg, w)
  for sub in ('train', 'val'):
    shutil.copytree(pristine, os.path.join(cfg.data.dir, sub))
  return cfg, w


def test_training_stops_before_any_step_on_a_damaged_set(pristine, tmp_path, capsys):
  cfg, w = _run_with_sets(tmp_path, pristine)
  _damage(os.path.join(cfg.data.dir, 'train'))
  with pytest.raises(SystemExit) as e:
    common.usage_errors(train_stage.run)(cfg, w)
  err = capsys.readouterr().err
  assert e.value.code == 2 and 'shard 1' in err and 'shard 2' in err and 'corrupted' in err
  assert f'python -m experiments.generate --workdir {w} --verify' in err
  assert not os.path.exists(os.path.join(w, 'ckpt'))


def test_generate_verify_mends_only_the_damaged_shards(pristine, tmp_path, monkeypatch):
  """`experiments.generate --verify` (the fake env standing in for the Playhouse): damaged
  shards moved aside and written again (in this process: the same bytes); an intact set is left
  as it is."""
  from playhouse_mjx.datasets import generate as gen
  cfg, w = _run_with_sets(tmp_path, pristine)
  train_dir = os.path.join(cfg.data.dir, 'train')
  _damage(train_dir)
  calls = []

  def fake_generate(ecfg, out, **kw):  # the set's own writer call, with the fake rollout
    calls.append(out)
    fake.write_fake_dataset(out, episodes=5, shard_size=2, episode_steps=STEPS)
    return 0

  monkeypatch.setattr(gen, 'generate', fake_generate)
  info = generate_stage.run(cfg, w, verify=True)
  assert info['mended_shards'] == {train_dir: 2, os.path.join(cfg.data.dir, 'val'): 0}
  assert verify.check(train_dir) == []
  for j in range(3):
    with open(_shard(train_dir, j), 'rb') as a, open(_shard(pristine, j), 'rb') as b:
      assert a.read() == b.read(), j
  assert sorted(os.listdir(os.path.join(
      train_dir, verify.DAMAGED_DIR))) == [writer.shard_name(1, 3),
                                           writer.shard_name(2, 3)]
