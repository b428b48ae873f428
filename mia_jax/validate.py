"""Config checks with errors that name the field, its limits and how to fix it."""
from __future__ import annotations

from mia_jax.heads import FEEDBACK_KEYS


def _need(cond, msg):
  if not cond:
    raise ValueError(msg)


def validate_model(m):
  _need(
      m.width % m.mmt_heads == 0,
      f'model.width={m.width} must be divisible by model.mmt_heads={m.mmt_heads}; '
      'pick e.g. width=512, mmt_heads=8')
  _need(m.lang_width % m.lang_heads == 0,
        f'model.lang_width={m.lang_width} must be divisible by model.lang_heads={m.lang_heads}')
  _need(
      len(m.vision_channels) == len(m.vision_strides),
      f'model.vision_channels {tuple(m.vision_channels)} and model.vision_strides '
      f'{tuple(m.vision_strides)} must have the same length (one per ResNet stage)')
  _need(all(s in (1, 2) for s in m.vision_strides),
        f'model.vision_strides={tuple(m.vision_strides)}: each stride must be 1 or 2')
  _need(
      len(m.memory_sizes) >= 1 and all(s > 0 for s in m.memory_sizes),
      f'model.memory_sizes={tuple(m.memory_sizes)} must list >= 1 positive LSTM size')
  _need(
      m.use_vision or m.use_language,
      'model.use_vision and model.use_language are both False: the agent would see nothing; '
      'enable at least one')
  _need(
      m.hierarchical or not m.substep_feedback,
      'model.substep_feedback=True needs model.hierarchical=True: it feeds the movement LSTM of '
      'the hierarchical agent (the flat agent has none); set one of them the other way')
  keys = tuple(m.feedback_keys)
  _need(
      isinstance(m.feedback_keys, (tuple, list)) and len(keys) >= 1 and
      set(keys) <= set(FEEDBACK_KEYS) and len(set(keys)) == len(keys),
      f'model.feedback_keys={m.feedback_keys!r}: expected a tuple of distinct names from '
      f'{FEEDBACK_KEYS}, e.g. "(\'grab\',)"')
  for f in ('width', 'mmt_layers', 'move_lstm', 'ternary_lstm', 'lang_width', 'lang_layers',
            'action_embed'):
    _need(int(m[f]) > 0, f'model.{f}={m[f]} must be a positive integer')


def validate_train(t, batch_size_per_device: int | None = None):
  _need(t.unroll >= 1, f'train.unroll={t.unroll} (K, high-level steps per window) must be >= 1')
  _need(
      0 <= t.burn_in < t.unroll,
      f'train.burn_in={t.burn_in} must be in [0, train.unroll={t.unroll}); it masks the first '
      'burn_in steps of each window out of the loss')
  _need(t.grad_accum >= 1, f'train.grad_accum={t.grad_accum} must be >= 1')
  _need(
      0.0 < t.text_rows <= 1.0,
      f'train.text_rows={t.text_rows} must be in (0, 1]: the share of macro steps the language '
      'policy is trained on (speaking ones first); 1.0 trains it on all of them')
  _need(t.warmup >= 0 and t.steps >= 1,
        f'train.steps={t.steps} must be >= 1, train.warmup={t.warmup} >= 0')
  if batch_size_per_device is not None:
    _need(
        batch_size_per_device % t.grad_accum == 0,
        f'per-device batch {batch_size_per_device} (train.batch_size / devices) must be divisible '
        f'by train.grad_accum={t.grad_accum}')
