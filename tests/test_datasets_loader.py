"""The disk loader: batch layout, window contents (offsets, masks, is_first), resume, sharding,
sets of the previous format version."""
import json
import os

import jax
import numpy as np
import pytest

from playhouse_mjx import specs
from playhouse_mjx.datasets import fake, features, loader, rollout, windows, writer

STEPS = 80  # 10 macro steps per episode
K = 6


@pytest.fixture(scope='module')
def ds_dir(tmp_path_factory):
  d = str(tmp_path_factory.mktemp('ld') / 'data')
  fake.write_fake_dataset(d, episodes=4, shard_size=2, episode_steps=STEPS)
  return d


@pytest.fixture(scope='module')
def episodes(ds_dir):
  src = writer.open_dataset(ds_dir)
  out = []
  for i in range(len(src)):
    rows = [src[i]['steps'][t] for t in range(STEPS)]
    out.append({
        'rgb': np.stack([r['observation']['rgb'] for r in rows]),
        'text': np.stack([r['observation']['text'] for r in rows]),
        'action': {
            k: np.stack([r['action'][k] for r in rows]) for k in specs.ACTION_SPEC
        }
    })
  return out


def test_shapes_and_dtypes(ds_dir):
  ld = loader.Loader(ds_dir, batch_size=4, seq_len=K, seed=0)
  b = next(ld)
  want = windows.batch_spec(4, K)
  got = jax.tree.map(lambda x: (x.shape, x.dtype), b)
  assert got == jax.tree.map(lambda sd: (sd[0], np.dtype(sd[1])),
                             want,
                             is_leaf=lambda x: isinstance(x, tuple))


def test_window_contents_offsets_masks(ds_dir, episodes):
  ld = loader.Loader(ds_dir, batch_size=8, seq_len=K, seed=3)
  offsets, padded, firsts = set(), 0, 0
  for i in range(6):
    b = ld.get_batch(i)
    for r, (e, o, k0) in enumerate(ld.windows_of(i)):
      offsets.add(o)
      ep = episodes[e]
      assert 0 <= o < 8
      for k in range(K):
        t = o + 8 * (k0 + k)
        valid = t + 8 <= STEPS
        assert b['mask'][r, k] == valid
        assert b['is_first'][r, k] == (k0 + k == 0)
        firsts += b['is_first'][r, k]
        if not valid:
          padded += 1
          assert b['action']['move_noop'][r, k].all() and (b['action']['move'][r, k] == 50).all()
          assert b['action']['text_noop'][r, k] == 1 and not b['obs']['rgb'][r, k].any()
          continue
        np.testing.assert_array_equal(b['obs']['rgb'][r, k], ep['rgb'][t])
        np.testing.assert_array_equal(b['obs']['text'][r, k], ep['text'][t])
        for name in windows.MOVEMENT_KEYS:
          np.testing.assert_array_equal(b['action'][name][r, k], ep['action'][name][t:t + 8])
        said = np.flatnonzero(ep['action']['text_noop'][t:t + 8] == 0)
        assert b['action']['text_noop'][r, k] == (0 if said.size else 1)
        want = ep['action']['text'][t + said[0]] if said.size else np.zeros(25, np.int32)
        np.testing.assert_array_equal(b['action']['text'][r, k], want)
  assert len(offsets) >= 5 and padded > 0 and firsts > 0


def test_no_offsets_puts_every_frame_on_a_closed_loop_step(ds_dir, episodes):
  """offsets=False (data.window_offsets, for an expert timed to frames): every window starts at
  o = 0, so its frames are the steps t % 8 == 0 that an agent sees in closed loop."""
  ld = loader.Loader(ds_dir, batch_size=8, seq_len=K, seed=3, offsets=False)
  starts = set()
  for i in range(6):
    b = ld.get_batch(i)
    for r, (e, o, k0) in enumerate(ld.windows_of(i)):
      assert o == 0
      starts.add(k0)
      np.testing.assert_array_equal(b['obs']['rgb'][r, 0], episodes[e]['rgb'][8 * k0])
  assert len(starts) >= 3  # the first macro step is still drawn


def test_macro_text_first_utterance():
  text = np.zeros((2, 8, 25), np.int32)
  noop = np.ones((2, 8), np.int32)
  text[0, 3, :2], noop[0, 3] = (7, 8), 0
  text[0, 5, :1], noop[0, 5] = 9, 0
  t, n = windows.macro_text(text, noop)
  assert list(n) == [0, 1] and list(t[0, :3]) == [7, 8, 0] and not t[1].any()


def test_resume_exact(ds_dir):
  a = loader.Loader(ds_dir, batch_size=4, seq_len=K, seed=7)
  for _ in range(3):
    next(a)
  s = a.state()
  want = next(a)
  b = loader.Loader(ds_dir, batch_size=4, seq_len=K, seed=7)
  b.restore(s)
  c = loader.Loader(ds_dir, batch_size=4, seq_len=K, seed=7, start_step=3)
  for other in (next(b), next(c)):
    jax.tree.map(np.testing.assert_array_equal, want, other)
  d = loader.Loader(ds_dir, batch_size=4, seq_len=K, seed=8, start_step=3)
  assert not np.array_equal(next(d)['obs']['rgb'], want['obs']['rgb'])
  with pytest.raises(ValueError, match='seed'):
    d.restore(s)


def test_process_sharding_and_devices(ds_dir):
  l0 = loader.Loader(ds_dir, batch_size=4, seq_len=K, process_index=0, process_count=2)
  l1 = loader.Loader(ds_dir, batch_size=4, seq_len=K, process_index=1, process_count=2)
  assert set(l0.episodes).isdisjoint(l1.episodes) and len(l0.episodes) + len(l1.episodes) == 4
  e0 = {e for i in range(5) for e, _, _ in l0.windows_of(i)}
  assert e0 <= set(l0.episodes)
  b = next(l0)
  assert b['mask'].shape == (2, K)
  sp = loader.split_for_devices(b, 2)
  assert sp['obs']['rgb'].shape == (2, 1, K, 72, 96, 3)
  with pytest.raises(ValueError, match='multiple of process_count'):
    loader.Loader(ds_dir, batch_size=3, seq_len=K, process_index=0, process_count=2)
  sub = loader.Loader(ds_dir, batch_size=4, seq_len=K, episodes=[1, 3])
  assert {e for i in range(5) for e, _, _ in sub.windows_of(i)} <= {1, 3}


def test_pool_sampling_deterministic(ds_dir):
  a = loader.Loader(ds_dir, batch_size=4, seq_len=K, seed=1, pool_size=2, pool_batches=3)
  b = loader.Loader(ds_dir, batch_size=4, seq_len=K, seed=1, pool_size=2, pool_batches=3)
  for i in range(4):
    assert a.windows_of(i) == b.windows_of(i)
  for q in range(2):
    eps = {e for i in range(3 * q, 3 * q + 3) for e, _, _ in a.windows_of(i)}
    assert len(eps) <= 2


def test_bad_inputs(tmp_path):
  with pytest.raises(writer.DatasetError, match='does not exist'):
    loader.Loader(str(tmp_path / 'missing'), batch_size=2, seq_len=2)
  assert features.decode_rgb(__import__('zlib').compress(bytes(72 * 96 * 3))).shape == (72, 96, 3)


def test_decoded_source_gives_same_batches(ds_dir):
  src = writer.open_dataset(ds_dir, decoders=features.skip_rgb_decoders())
  a = loader.Loader(ds_dir, batch_size=4, seq_len=K, seed=2)
  b = loader.Loader(src, batch_size=4, seq_len=K, seed=2)
  jax.tree.map(np.testing.assert_array_equal, next(a), next(b))


def test_make_batches_interface(ds_dir):
  make = loader.make_batches(ds_dir, batch_size=2, seq_len=3, seed=4)
  it = make(0)
  first = [next(it) for _ in range(3)]
  jax.tree.map(np.testing.assert_array_equal, first[2], next(make(2)))


def test_cache_is_bounded_by_megabytes_and_changes_no_batch(ds_dir):
  """A cache too small for one episode keeps only the newest; batches equal an unbounded cache's."""
  big = loader.Loader(ds_dir, batch_size=4, seq_len=K, seed=3)
  small = loader.Loader(ds_dir, batch_size=4, seq_len=K, seed=3, cache_mb=1e-6)
  seen = set()
  for i in range(3):
    jax.tree.map(np.testing.assert_array_equal, next(big), next(small))
    seen |= {e for e, _, _ in big.windows_of(i)}
  assert len(small._cache) == 1 and len(big._cache) == len(seen) >= 2
  assert big._cache_bytes == sum(e['nbytes'] for e in big._cache.values()) > 0
  with pytest.raises(ValueError, match='cache_mb'):
    loader.Loader(ds_dir, batch_size=4, seq_len=K, cache_mb=0)


def test_prefetch_keeps_order_and_reraises(ds_dir):
  """Read ahead in a thread: the same batches in the same order, then the iterator's own error."""
  from mia_jax.data import Prefetch

  def batches():
    ld = loader.Loader(ds_dir, batch_size=4, seq_len=K, seed=5)
    for _ in range(4):
      yield next(ld)
    raise OSError('disk gone')

  want = list(zip(range(4), batches()))
  pf = Prefetch(batches(), depth=2)
  for _, w in want:
    jax.tree.map(np.testing.assert_array_equal, w, next(pf))
  for _ in range(2):  # the error, and again on the next call
    with pytest.raises(OSError, match='disk gone'):
      next(pf)
  pf.close()
  ends = Prefetch(iter([1]), depth=1)
  assert next(ends) == 1
  with pytest.raises(StopIteration):
    next(ends)
  ends.close()


def _as_version_1_0(src: str, dst: str, batch: int = 4) -> None:
  """The set at `src` as version 1.0.0 wrote it: the same episodes without the RLDS reward,
  discount and language_instruction, ArrayRecord only, the metadata of that version."""
  os.makedirs(dst)
  prog = json.load(open(os.path.join(src, writer.PROGRESS)))
  old = features.episode_features('1.0.0')
  n = len(prog['shards'])
  for j in range(n):
    s = prog['shards'][str(j)]
    eps = [
        ep for ep, _ in rollout.rollout_episodes(
            fake.fake_rollout(STEPS, batch), 0, s['episode_ids'], env_name='fake')
    ]
    for ep in eps:
      for k in ('reward', 'discount', 'language_instruction'):
        del ep['steps'][k]
    path = os.path.join(dst, writer.shard_name(j, n))
    writer.write_records(path, [old.serialize_example(ep) for ep in eps])
    s['bytes'] = os.path.getsize(path)
    del s['tfrecord_bytes']
  prog['version'] = '1.0.0'
  del prog['args']['file_formats']
  json.dump(prog, open(os.path.join(dst, writer.PROGRESS), 'w'))
  info = json.load(open(os.path.join(src, 'dataset_info.json')))
  info.update(version='1.0.0', fileFormat='array_record')
  del info['alternativeFileFormats']
  json.dump(info, open(os.path.join(dst, 'dataset_info.json'), 'w'))
  old.save_config(dst)
  for name in ('stats.json', 'stats.md'):
    open(os.path.join(dst, name), 'w').write(open(os.path.join(src, name)).read())


def test_a_set_of_version_1_0_trains_as_before_and_is_left_as_it_is(ds_dir, tmp_path, capsys):
  """A 1.0.0 set (on disk in earlier runs) gives the loader the batches the same episodes give
  in today's format, alone and beside a new set (DAgger rounds); generating into it again leaves
  it as it is and says so; an unfinished one is refused with the way out."""
  from playhouse_mjx.datasets import generate, verify
  old = str(tmp_path / 'old')
  _as_version_1_0(ds_dir, old)
  assert writer.dataset_version(old) == '1.0.0' and verify.check(old) == []
  for a, b in ((ds_dir, old), ([ds_dir, old], [old, ds_dir])):
    la = loader.Loader(a, batch_size=4, seq_len=K, seed=5)
    lb = loader.Loader(b, batch_size=4, seq_len=K, seed=5)
    for _ in range(2):
      jax.tree.map(np.testing.assert_array_equal, next(la), next(lb))
  before = {n: open(os.path.join(old, n), 'rb').read() for n in os.listdir(old)}
  table = fake.write_fake_dataset(old, episodes=4, shard_size=2, episode_steps=STEPS)
  assert table['episodes'] == 4
  assert {n: open(os.path.join(old, n), 'rb').read() for n in os.listdir(old)} == before
  cli = str(tmp_path / 'cli_old')  # the same through the CLI's generate (its own arguments)
  argv = ['--episodes', '2', '--env', 'fake', '--shard-size', '2', '--batch', '2']
  argv += ['--episode-steps', str(STEPS), '--jax-cache', '']
  assert generate.main(['--out', str(tmp_path / 'cli_new')] + argv) == 0
  _as_version_1_0(str(tmp_path / 'cli_new'), cli, batch=2)
  capsys.readouterr()
  assert generate.main(['--out', cli] + argv) == 0
  assert 'finished set of version 1.0.0' in capsys.readouterr().err
  os.remove(os.path.join(old, 'dataset_info.json'))
  with pytest.raises(writer.DatasetError, match='unfinished .* version .1.0.0.*new directory'):
    fake.write_fake_dataset(old, episodes=4, shard_size=2, episode_steps=STEPS)
