"""The on-disk episode format: a TFDS `FeaturesDict` in the RLDS layout, readable without TensorFlow.

One record = one episode `{steps: Dataset({...}), episode_metadata: {...}}` (RLDS; see
docs/architecture.md, "Data flow"). Every
feature is a `tfds.features.Tensor` (no `Image`/`Text` decoding that would need TF); the camera
frames are zlib-compressed per step (`encoding='zlib'`). Steps are RLDS steps: `observation[t]` is
what the solver saw before acting, `action[t]` what it did there, `reward[t]` what the judge gave
for it (1 on the step an instruction is judged a success; `privileged/reward[t]` is the reward of
the step before, so `reward[t] == privileged/reward[t + 1]`), `discount[t]` 1 (0 only on a
terminal step: there are none), `language_instruction[t]` the setter's instruction in force (the
utterance that gave it, decoded; '' while no instruction is live; a clarifying reply changes
`observation/text`, not this). Episodes end on the time limit, so `is_terminal` is False
everywhere and `is_last` is True on the final step only.

Versions: 1.1.0 added `reward`, `discount` and `language_instruction` (the fields RLDS and
Open X-Embodiment readers expect); 1.0.0 sets lack them and still load for training
(`READ_VERSIONS`; `episode_features(version)` gives each version's features).
"""
from __future__ import annotations

import numpy as np
import tensorflow_datasets as tfds

from playhouse_mjx import specs

DATASET_NAME = 'mia_playhouse'
VERSION = '1.1.0'
READ_VERSIONS = ('1.0.0', VERSION)  # versions the loader reads (see the module doc)
SPLIT = 'train'

# Small per-step dict of privileged state, for analysis only (never fed to the agent).
PRIVILEGED_SPEC = {
    'solver_pos': ((2,), np.float32),
    'solver_yaw': ((), np.float32),
    'solver_pitch': ((), np.float32),
    'held': ((), np.int32),
    'prompt': ((), np.int32),
    'n_instr': ((), np.int32),
    'n_success': ((), np.int32),
    'success': ((), np.bool_),
    'reward': ((), np.float32),
}

# Episode metadata: name -> (shape, dtype). Strings are variable-length object arrays.
METADATA_SPEC = {
    'seed': ((), np.int64),  # the generator's --seed
    'episode_id': ((), np.int64),  # key = fold_in(PRNGKey(seed), episode_id)
    'env': ((), np.object_),  # 'tiny' | 'default' | 'fake' ...
    'num_steps': ((), np.int32),
    'prompt_ids': ((None,), np.int32),  # one per instruction, in order
    'prompts': ((None,), np.object_),  # prompt names (language.PROMPTS) or str(id)
    'instr_success': ((None,), np.bool_),  # judged success per instruction
    'instr_cut': ((None,), np.bool_),  # unfinished: cut off by the episode's end (last one only)
    'instr_steps': ((None,), np.int32),  # steps from instruction to success (or to its end)
    'setter_utterances': ((None,), np.object_),  # decoded, in order
    'setter_utterance_steps': ((None,), np.int32),
    'solver_utterances': ((None,), np.object_),
    'solver_utterance_steps': ((None,), np.int32),
    'idle_steps': ((), np.int32),  # steps with no movement and no utterance
    'has_drum': ((), np.bool_),
}


def _t(shape, dtype, **kw):
  return tfds.features.Tensor(shape=shape, dtype=dtype, **kw)


def _check_version(version: str) -> None:
  if version not in READ_VERSIONS:
    raise ValueError(f'{DATASET_NAME} version {version!r}: this code knows {READ_VERSIONS}')


def episode_features(version: str = VERSION) -> tfds.features.FeaturesDict:
  """The `FeaturesDict` of one episode (RLDS layout) as sets of `version` hold it."""
  _check_version(version)
  obs = {
      'rgb': _t(specs.OBS_SPEC['rgb'][0], np.uint8, encoding='zlib'),
      'text': _t(specs.OBS_SPEC['text'][0], np.int32)
  }
  action = {k: _t(shape, np.int32) for k, (shape, _) in specs.ACTION_SPEC.items()}
  priv = {k: _t(shape, dt) for k, (shape, dt) in PRIVILEGED_SPEC.items()}
  steps = {
      'observation': obs,
      'action': action,
      'privileged': priv,
      'is_first': _t((), np.bool_),
      'is_last': _t((), np.bool_),
      'is_terminal': _t((), np.bool_),
  }
  if version != '1.0.0':
    steps.update(reward=_t((), np.float32),
                 discount=_t((), np.float32),
                 language_instruction=_t((), np.object_))
  steps = tfds.features.Dataset(steps)
  meta = {k: _t(shape, dt) for k, (shape, dt) in METADATA_SPEC.items()}
  return tfds.features.FeaturesDict({'steps': steps, 'episode_metadata': meta})


def parser(version: str = VERSION):
  """A numpy parser of serialized episodes of `version` -> nested dict of [T, ...] arrays, frames
  as zlib bytes.

  Much faster than decoding step by step (`as_data_source()` decodes each step on access).
  """
  from tensorflow_datasets.core import example_parser
  return example_parser.ExampleParserNp(episode_features(version).get_serialized_info())


def skip_rgb_decoders() -> dict:
  """Decoders that leave the frames as zlib bytes (the loader decompresses only what it uses)."""
  return {'steps': {'observation': {'rgb': tfds.decode.SkipDecoding()}}}


def decode_rgb(blob: bytes) -> np.ndarray:
  """zlib bytes of one frame -> u8[72, 96, 3] (the inverse of Tensor(encoding='zlib'))."""
  import zlib
  return np.frombuffer(zlib.decompress(blob), np.uint8).reshape(specs.OBS_SPEC['rgb'][0])
