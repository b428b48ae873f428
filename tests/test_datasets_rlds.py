"""A tf.data RLDS consumer reads a set `experiments.generate` wrote (the way Open X-Embodiment /
Octo pipelines do): `tfds.builder_from_directory(d).as_dataset()` reads the TFRecord copy, every
step carries the RLDS standard fields, and every step equals the ArrayRecord read
(`as_data_source()`). The fake env and expert stand in for the Playhouse (whose compile takes
minutes); everything else is the stage's own code.

TensorFlow comes with the optional extra (`pip install -e '.[rlds]'`), never with the package:
without it this test skips, except where MIA_REQUIRE_TF is set. CI (.ci/run) installs the extra
and sets it, so there a missing TensorFlow fails the test instead.
"""
import functools
import os

import numpy as np
import pytest

from playhouse_mjx import specs
from playhouse_mjx.datasets import fake, writer

STEPS, EPISODES = 80, 4
RLDS_FIELDS = ('observation', 'action', 'reward', 'discount', 'is_first', 'is_last', 'is_terminal',
               'language_instruction')


@pytest.fixture(scope='module')
def tf():
  os.environ.setdefault('TF_CPP_MIN_LOG_LEVEL', '2')
  try:
    import tensorflow
  except ImportError:
    if os.environ.get('MIA_REQUIRE_TF'):
      pytest.fail("MIA_REQUIRE_TF is set but TensorFlow is missing: pip install -e '.[rlds]'")
    pytest.skip("needs TensorFlow: pip install -e '.[rlds]'")
  return tensorflow


@pytest.fixture(scope='module')
def ds_dir(tmp_path_factory):
  """The training set of a `tiny` run, written by `experiments.generate`."""
  from experiments import common
  from experiments import generate as generate_stage
  from experiments.configs import mia
  from playhouse_mjx.datasets import generate as gen
  w = str(tmp_path_factory.mktemp('rlds') / 'run')
  cfg = mia.get_config('tiny')
  cfg.env.episode_steps = STEPS
  cfg.data.update(episodes=EPISODES, val_episodes=1, gen_batch=4)
  cfg = common.resolve_config(cfg, w)
  with pytest.MonkeyPatch.context() as mp:
    mp.setattr(gen, 'make_env_expert', lambda name, c: (fake.FakeEnv(c), fake.FakeExpert))
    mp.setattr(gen, 'generate', functools.partial(gen.generate, jax_cache=''))  # the test's cache
    generate_stage.run(cfg, w)
  return common.data_dirs(cfg, w)[0]


def _flat(tree, prefix=''):
  """{'a/b': leaf} of a nested dict."""
  out = {}
  for k, v in tree.items():
    out.update(_flat(v, f'{prefix}{k}/') if isinstance(v, dict) else {prefix + k: v})
  return out


def test_tf_data_reads_every_rlds_field_equal_to_the_array_record_read(tf, ds_dir):
  import tensorflow_datasets as tfds
  ds = tfds.builder_from_directory(ds_dir).as_dataset(split='train')
  spec = ds.element_spec['steps'].element_spec
  assert set(RLDS_FIELDS) <= set(spec)
  want = {
      'observation/rgb': (tf.uint8, specs.OBS_SPEC['rgb'][0]),
      'observation/text': (tf.int32, specs.OBS_SPEC['text'][0]),
      'reward': (tf.float32, ()),
      'discount': (tf.float32, ()),
      'is_first': (tf.bool, ()),
      'is_last': (tf.bool, ()),
      'is_terminal': (tf.bool, ()),
      'language_instruction': (tf.string, ()),
      **{
          f'action/{k}': (tf.int32, shape) for k, (shape, _) in specs.ACTION_SPEC.items()
      }
  }
  got = {k: (s.dtype, tuple(s.shape)) for k, s in _flat(spec).items()}
  assert {k: got[k] for k in want} == want
  src = writer.open_dataset(ds_dir)
  n = 0
  for i, ep in enumerate(ds):  # the TFRecord shards in order: record i of the ArrayRecord read
    ref = src[i]
    assert int(ep['episode_metadata']['episode_id']) == int(ref['episode_metadata']['episode_id'])
    steps = next(iter(ep['steps'].batch(STEPS + 1)))  # the whole episode, one [T, ...] batch
    rows = [_flat(ref['steps'][t]) for t in range(len(ref['steps']))]
    flat = _flat(steps)
    assert set(flat) == set(rows[0])  # privileged/* too
    for key, val in flat.items():
      np.testing.assert_array_equal(val.numpy(), np.stack([r[key] for r in rows]), err_msg=key)
    assert steps['is_first'].numpy().tolist() == [True] + [False] * (STEPS - 1)
    assert steps['is_last'].numpy().tolist() == [False] * (STEPS - 1) + [True]
    assert not steps['is_terminal'].numpy().any() and (steps['discount'].numpy() == 1).all()
    n += 1
  assert n == len(src) == EPISODES


def test_a_step_stream_sums_the_judges_rewards(tf, ds_dir):
  """The usual RLDS reduction over the flat stream of steps (episode boundaries by is_first /
  is_last): every kept fake episode has its 2 judged successes."""
  import tensorflow_datasets as tfds
  ds = tfds.builder_from_directory(ds_dir).as_dataset(split='train')
  steps = ds.flat_map(lambda ep: ep['steps'])
  totals = steps.reduce((0.0, 0, 0), lambda acc, s: (acc[0] + s['reward'], acc[1] + tf.cast(
      s['is_first'], tf.int32), acc[2] + tf.cast(s['is_last'], tf.int32)))
  assert [float(totals[0]), int(totals[1]), int(totals[2])] == [2.0 * EPISODES, EPISODES, EPISODES]
  said = steps.filter(lambda s: tf.strings.length(s['language_instruction']) > 0)
  assert 0 < int(said.reduce(0, lambda c, _: c + 1)) < EPISODES * STEPS
