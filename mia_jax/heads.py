"""Action heads of MIA: movement policy (autoregressive across heads) and language policy.

Movement autoregression, in the paper's order: move -> look x -> look y -> rotate (x, y, z, each
three coarse-to-fine ternary digits) -> push/pull (three digits). The 12 ternary digits are
chosen one after another by a small LSTM (the "recursive" head), so rotation x, y condition z and
move, look, rotation condition push/pull. Grab and the movement no-op bit read the movement
feature only. There is no autoregression across time.

Every head works in two modes with one code path: given `actions` (teacher forcing, training)
the chosen values are the data's; given `actions=None` they are sampled with `key` (or argmax
when `greedy`: True for every head, or a tuple of the head names that take the argmax).
"""
from __future__ import annotations

from typing import Any, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from mia_jax.layers import MLP, Block, Embed, LSTMCell
from playhouse_mjx import specs

N_TERNARY = 12  # 3 rotation axes x 3 digits + 3 push/pull digits

GREEDY_HEADS = (*specs.MOVEMENT_KEYS, 'text_noop', 'text')  # names `greedy` may list
FEEDBACK_KEYS = ('move_noop', 'grab', 'move', 'look')  # names model.feedback_keys may list


def is_greedy(greedy, name: str) -> bool:
  """`greedy` is a bool (every head) or a tuple of head names (those heads argmax, the others
  sample): whether head `name` takes the argmax."""
  return greedy if isinstance(greedy, bool) else name in greedy


def pick(logits, key, greedy, temperature=1.0):
  """argmax when `greedy` (or no key), else a sample from softmax(logits / temperature)."""
  if greedy or key is None:
    return jnp.argmax(logits, -1).astype(jnp.int32)
  return jax.random.categorical(key, logits.astype(jnp.float32) / temperature, -1).astype(jnp.int32)


def _choose(logits, teacher, key, greedy, temperature=1.0):
  if teacher is not None:
    return teacher.astype(jnp.int32)
  return pick(logits, key, greedy, temperature)


def ternary_to_code(d):
  """Digits [..., 3] (coarse first) -> code 0..26 (inverse of specs.ternary_digits)."""
  return d[..., 0] * 9 + d[..., 1] * 3 + d[..., 2]


class _TernaryStep(nn.Module):
  """One digit of the recursive ternary head: LSTM over (context, previous digit, position)."""
  size: int
  teacher: bool
  greedy: tuple[bool, bool]  # (rotate digits 0-8, push_pull digits 9-11) take the argmax
  temperature: float = 1.0
  dtype: Any = jnp.float32

  @nn.compact
  def __call__(self, carry, xs, base):
    state, prev = carry
    i, teacher_digit, key = xs
    digit_embed = Embed(4, self.size, self.dtype, name='digit_embed')  # 3 = start
    pos_embed = Embed(N_TERNARY, self.size, self.dtype, name='pos_embed')
    x = base + digit_embed(prev) + pos_embed(i)
    state, y = LSTMCell(self.size, self.dtype, name='lstm')(state, x)
    logits = nn.Dense(3, dtype=self.dtype, name='out')(y)
    rot, pp = (_choose(logits, teacher_digit if self.teacher else None, key, g, self.temperature)
               for g in self.greedy)
    d = rot if self.greedy[0] == self.greedy[1] else jnp.where(i < 9, rot, pp)
    return (state, d), (logits, d)


class MovementPolicy(nn.Module):
  """Logits (and chosen values) of every movement field for features `h` [N, D]."""
  hidden: Sequence[int] = (256,)
  embed: int = 32
  ternary_size: int = 128
  dtype: Any = jnp.float32

  @nn.compact
  def __call__(self, h, actions=None, key=None, greedy=False, temperature=1.0):
    a = actions or {}
    keys = list(jax.random.split(key, 7)) if key is not None else [None] * 7
    mlp = lambda out, name: MLP(self.hidden, out, self.dtype, name=name)
    emb = lambda n, name: Embed(n, self.embed, self.dtype, name=name)
    n = h.shape[0]
    logits, out = {}, {}

    logits['move_noop'] = mlp(2, 'move_noop')(h)
    g = lambda name: is_greedy(greedy, name)
    out['move_noop'] = _choose(logits['move_noop'], a.get('move_noop'), keys[0], g('move_noop'),
                               temperature)
    logits['grab'] = mlp(2, 'grab')(h)
    out['grab'] = _choose(logits['grab'], a.get('grab'), keys[1], g('grab'), temperature)

    logits['move'] = mlp(2 * specs.MOVE_BINS, 'move')(h).reshape(n, 2, specs.MOVE_BINS)
    out['move'] = _choose(logits['move'], a.get('move'), keys[2], g('move'), temperature)
    ctx = jnp.concatenate([h, emb(specs.MOVE_BINS, 'move_embed')(out['move']).reshape(n, -1)], -1)

    look_embed = emb(specs.LOOK_BINS, 'look_embed')
    teacher_look = a.get('look')
    lx = mlp(specs.LOOK_BINS, 'look_x')(ctx)
    look_x = _choose(lx, None if teacher_look is None else teacher_look[:, 0], keys[3], g('look'),
                     temperature)
    ly = mlp(specs.LOOK_BINS, 'look_y')(jnp.concatenate([ctx, look_embed(look_x)], -1))
    look_y = _choose(ly, None if teacher_look is None else teacher_look[:, 1], keys[4], g('look'),
                     temperature)
    logits['look'] = jnp.stack([lx, ly], 1)
    out['look'] = jnp.stack([look_x, look_y], 1)
    ctx = jnp.concatenate([ctx, look_embed(out['look']).reshape(n, -1)], -1)

    # Recursive ternary head: 12 digits, each conditioned on all the previous ones.
    teacher_digits = None
    if 'rotate' in a:
      teacher_digits = jnp.concatenate(
          [specs.ternary_digits(a['rotate']).reshape(n, 9),
           specs.ternary_digits(a['push_pull'])], -1)
    t = self.ternary_size
    base = nn.Dense(t, dtype=self.dtype, name='ternary_in')(ctx)
    teach = teacher_digits is not None
    tdig = (teacher_digits.T if teach else jnp.zeros((N_TERNARY, n), jnp.int32))
    # Keys are unused when teacher-forced or greedy; a fixed one keeps the scan's inputs uniform.
    tkeys = jax.random.split(keys[6] if key is not None else jax.random.key(0), N_TERNARY)
    scan = nn.scan(_TernaryStep,
                   variable_broadcast='params',
                   split_rngs={'params': False},
                   in_axes=(0, nn.broadcast))
    state = (jnp.zeros((n, t), jnp.float32), jnp.zeros((n, t), jnp.float32))
    carry0 = (state, jnp.full((n,), 3, jnp.int32))
    _, (t_logits, digits) = scan(t,
                                 teach, (g('rotate') or key is None, g('push_pull') or key is None),
                                 temperature,
                                 self.dtype,
                                 name='ternary')(carry0, (jnp.arange(N_TERNARY), tdig, tkeys), base)
    t_logits = jnp.moveaxis(t_logits, 0, 1)  # [N, 12, 3]
    digits = jnp.moveaxis(digits, 0, 1)
    logits['rotate'] = t_logits[:, :9].reshape(n, 3, 3, 3)  # [N, axis, digit, 3]
    logits['push_pull'] = t_logits[:, 9:]  # [N, digit, 3]
    out['rotate'] = ternary_to_code(digits[:, :9].reshape(n, 3, 3))
    out['push_pull'] = ternary_to_code(digits[:, 9:])
    return logits, out


class LanguagePolicy(nn.Module):
  """Causal transformer over 25 token positions, conditioned on the memory output.

  Position 0 holds a projection of the memory state; position j > 0 holds the embedding of
  token j-1. Position j predicts token j (teacher forcing in training).
  """
  width: int = 256
  layers: int = 4
  heads: int = 8
  dtype: Any = jnp.float32
  onehot_embed: bool = False

  @nn.compact
  def __call__(self, mem, tokens):
    """mem [N, M], tokens int [N, 25] -> logits [N, 25, VOCAB]."""
    n, length = tokens.shape
    cond = nn.Dense(self.width, dtype=self.dtype, name='cond')(mem)
    tok = Embed(specs.VOCAB_SIZE, self.width, self.dtype, self.onehot_embed,
                name='embed')(tokens[:, :-1])
    pos = self.param('pos', nn.initializers.normal(0.02), (length, self.width))
    x = jnp.concatenate([cond[:, None], tok], 1) + pos.astype(self.dtype)
    mask = jnp.tril(jnp.ones((length, length), bool))[None, None]
    for i in range(self.layers):
      x = Block(self.width, self.heads, 4, self.dtype, name=f'block_{i}')(x, mask)
    x = nn.LayerNorm(dtype=self.dtype, name='ln_out')(x)
    return nn.Dense(specs.VOCAB_SIZE, dtype=self.dtype, name='out')(x)
