"""The MIA network: ResNet + multi-modal transformer -> LSTM memory -> hierarchical movement
LSTM + movement heads, and a transformer language policy. Section 3 of the paper.

Shapes (baseline): rgb [72, 96, 3] -> ResNet 18x24xC -> 432 visual tokens of width 512. The
multi-modal transformer (MMT) has queries = 2 CLS + 32 language tokens; keys/values = the 432
visual tokens + the queries (visual tokens are never updated, only attended to). Output =
concat(CLS_0, CLS_1, mean of the valid query outputs) = 1536. Memory: 2-layer 1024 LSTM.
Hierarchical: a movement LSTM fed the memory output unrolls 8 internal steps per observation
(zero state at each observation) and feeds the movement heads at each. Flat: the memory LSTM
itself runs 8 steps per observation frame (same frame, 8 agent steps) and feeds the heads.
Language (no-op bit + utterance) is emitted once per observation from the memory output (flat:
from the first of the 8 steps).
With `model.substep_feedback` (not in the paper; hierarchical only) the movement LSTM's input at
internal step j also holds an embedding of the movement action chosen at step j-1 (its fields
`model.feedback_keys`; a start id at j = 0): the data's in training, the sampled one in acting,
so the 8 steps of one observation are chosen in sequence rather than independently (a grab
pressed at step j is seen at step j+1).
"""
from __future__ import annotations

import math
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import ml_collections

from mia_jax.heads import FEEDBACK_KEYS, LanguagePolicy, MovementPolicy
from mia_jax.layers import MLP, Block, Embed, LSTMStack, lstm_zeros
from mia_jax.vision import ResNet
from playhouse_mjx import specs


def _start_id(k: str) -> int:
  """The id one past field k's range: 'no previous step' at internal step 0."""
  return specs.ACTION_SPEC[k][1]


def _components(k: str) -> int:
  """Trailing component axes of field k (move, look: 1; grab, move_noop: 0)."""
  return len(specs.ACTION_SPEC[k][0])


def previous_substep(moves: dict, keys=FEEDBACK_KEYS) -> dict:
  """Movement actions [..., 8, ...] -> for the fields `keys`, the action of the internal step
  before each (start ids at step 0): the teacher-forced input of `model.substep_feedback`."""
  out = {}
  for k in keys:
    x = moves[k].astype(jnp.int32)
    axis = x.ndim - 1 - _components(k)  # the 8-step axis
    first = jnp.full_like(jax.lax.slice_in_dim(x, 0, 1, axis=axis), _start_id(k))
    out[k] = jnp.concatenate([first, jax.lax.slice_in_dim(x, 0, specs.MACRO - 1, axis=axis)], axis)
  return out


class SubstepFeedback(nn.Module):
  """Embeds one internal step's movement action (the fields `keys` of FEEDBACK_KEYS, start ids
  allowed) -> [..., E per field and component]."""
  features: int
  keys: tuple[str, ...] = FEEDBACK_KEYS
  dtype: Any = jnp.float32

  @nn.compact
  def __call__(self, prev):
    parts = []
    for k in FEEDBACK_KEYS:  # a fixed order, whatever the order of `keys`
      if k not in self.keys:
        continue
      x = prev[k]
      e = Embed(_start_id(k) + 1, self.features, self.dtype, name=f'{k}_embed')(x)
      parts.append(e.reshape(x.shape[:x.ndim - _components(k)] + (-1,)))
    return jnp.concatenate(parts, -1)


def visual_grid(mcfg) -> tuple[int, int]:
  """(H', W') of the ResNet output for the contract's 72x96 image ('SAME' padding)."""
  s = math.prod(mcfg.vision_strides)
  return -(-specs.IMG_H // s), -(-specs.IMG_W // s)


class MIA(nn.Module):
  """The whole agent. `cfg` is a FrozenConfigDict of `config.model`."""
  cfg: Any
  dtype: Any = jnp.float32

  def setup(self):
    c, dt = self.cfg, self.dtype
    w = c.width
    if c.use_vision:
      self.vision = ResNet(tuple(c.vision_channels), tuple(c.vision_strides), c.vision_blocks, w,
                           dt)
      gh, gw = visual_grid(c)
      self.vis_pos = self.param('vis_pos', nn.initializers.normal(0.02), (gh * gw, w))
    if c.use_language:
      self.text_embed = Embed(specs.VOCAB_SIZE, w, dt, c.onehot_embed)
      self.text_pos = self.param('text_pos', nn.initializers.normal(0.02),
                                 (specs.SETTER_TEXT_LEN, w))
    self.cls = self.param('cls', nn.initializers.normal(0.02), (2, w))
    self.mmt = [
        Block(w, c.mmt_heads, c.mlp_ratio, dt, name=f'mmt_{i}') for i in range(c.mmt_layers)
    ]
    self.mmt_ln = nn.LayerNorm(dtype=dt)
    self.memory = LSTMStack(tuple(c.memory_sizes), dt)
    if c.hierarchical:
      self.move_core = LSTMStack((c.move_lstm,), dt)
      if c.substep_feedback:
        self.feedback = SubstepFeedback(c.action_embed, tuple(c.feedback_keys), dt)
    self.movement = MovementPolicy(tuple(c.head_hidden), c.action_embed, c.ternary_lstm, dt)
    self.text_noop = MLP(tuple(c.head_hidden), 2, dt)
    self.language = LanguagePolicy(c.lang_width, c.lang_layers, c.lang_heads, dt, c.onehot_embed)
    if c.use_cr:
      self.discriminator = MLP(tuple(c.cr_hidden), 1, dt)

  # --- perception -----------------------------------------------------------------------------
  def encode_vision(self, rgb):
    """uint8 [N, 72, 96, 3] -> visual tokens [N, S, W] (None without vision)."""
    if not self.cfg.use_vision:
      return None
    x = self.vision(rgb)
    n = x.shape[0]
    return x.reshape(n, -1, x.shape[-1]) + self.vis_pos.astype(self.dtype)

  def fuse(self, vis, text):
    """MMT over visual tokens [N, S, W] (or None) and setter tokens [N, 32] -> [N, 3W]."""
    n = text.shape[0]
    q = jnp.broadcast_to(self.cls.astype(self.dtype), (n, 2, self.cfg.width))
    qmask = jnp.ones((n, 2), bool)
    if self.cfg.use_language:
      q = jnp.concatenate([q, self.text_embed(text) + self.text_pos.astype(self.dtype)], 1)
      qmask = jnp.concatenate([qmask, text != 0], 1)
    kmask = qmask if vis is None else jnp.concatenate([jnp.ones(vis.shape[:2], bool), qmask], 1)
    mask = kmask[:, None, None, :]
    x = q
    for blk in self.mmt:
      x = blk(x, mask, vis)
    x = self.mmt_ln(x)
    m = qmask.astype(x.dtype)[..., None]
    mean = (x * m).sum(1) / m.sum(1)
    return jnp.concatenate([x[:, 0], x[:, 1], mean], -1)

  def discriminate(self, emb):
    return self.discriminator(emb)[..., 0]

  # --- memory and features -------------------------------------------------------------------
  def movement_features(self, mem, prev=None):
    """Memory output [N, M] -> movement features [N, 8, D] (hierarchical) or [N, 1, M] (flat).
    `prev`: with model.substep_feedback, each internal step's previous action ([N, 8, ...],
    `previous_substep`)."""
    if not self.cfg.hierarchical:
      return mem[:, None]
    n = mem.shape[0]
    xs = jnp.broadcast_to(mem[:, None], (n, specs.MACRO, mem.shape[-1]))
    if self.cfg.substep_feedback:
      xs = jnp.concatenate([xs, self.feedback(prev)], -1)
    _, h = self.move_core(lstm_zeros(n, (self.cfg.move_lstm,)), xs, jnp.zeros((n, specs.MACRO),
                                                                              bool))
    return h

  def core(self, carry, emb, is_first, prev=None):
    """Memory over K observations: emb [B, K, E] -> (carry, mem_lang [B, K, M], feats [B, K, 8, D]).
    `prev` [B, K, 8, ...]: the previous internal step's actions (model.substep_feedback)."""
    b, k = emb.shape[:2]
    if self.cfg.hierarchical:
      carry, mem = self.memory(carry, emb, is_first)
      if prev is not None:
        prev = {kk: v.reshape((b * k,) + v.shape[2:]) for kk, v in prev.items()}
      feats = self.movement_features(mem.reshape(b * k, -1), prev).reshape(b, k, specs.MACRO, -1)
      return carry, mem, feats
    x = jnp.repeat(emb, specs.MACRO, axis=1)  # [B, 8K, E]: each frame seen on 8 agent steps
    resets = jnp.zeros((b, k, specs.MACRO), bool).at[:, :,
                                                     0].set(is_first).reshape(b, k * specs.MACRO)
    carry, mem = self.memory(carry, x, resets)
    mem = mem.reshape(b, k, specs.MACRO, -1)
    return carry, mem[:, :, 0], mem

  # --- the heads -----------------------------------------------------------------------------
  def policy(self, feats, actions=None, key=None, greedy=False, temperature=1.0):
    return self.movement(feats, actions, key, greedy, temperature)

  def speak_noop(self, mem):
    return self.text_noop(mem)

  def speak_logits(self, mem, tokens):
    return self.language(mem, tokens)

  # --- training forward ----------------------------------------------------------------------
  def __call__(self, batch, carry, cr_text=None, text_rows: int | None = None):
    """Teacher-forced forward over a batch of windows (see mia_jax.data for the layout).

    Returns (outputs, carry). outputs: 'movement' logits (each [B, K, 8, ...]), 'text_noop'
    [B, K, 2], 'text' [B, K, 25, V], and, with CR, 'cr_match' / 'cr_mismatch' logits [B, K].
    With `text_rows` = R < B*K the language policy runs only on R macro steps, the speaking ones
    first ('text' is [R, 25, V], 'text_rows' i32[R] their flat indices into B*K): the solver is
    silent on most steps, whose text logits the loss never reads, and the 4,000-way output layer
    dominates the cost of small agents.
    """
    obs, act = batch['obs'], batch['action']
    b, k = batch['is_first'].shape
    rgb = obs['rgb'].reshape((b * k,) + obs['rgb'].shape[2:])
    text = obs['text'].reshape(b * k, -1)
    vis = self.encode_vision(rgb)
    emb = self.fuse(vis, text)
    out = {}
    if self.cfg.use_cr:
      if cr_text is None:  # local modular shift n -> n+1 of the batch (train_step's is global)
        cr_text = jnp.roll(obs['text'], -1, axis=0)
      shifted = cr_text.reshape(b * k, -1)
      out['cr_match'] = self.discriminate(emb).reshape(b, k)
      out['cr_mismatch'] = self.discriminate(self.fuse(vis, shifted)).reshape(b, k)
    prev = previous_substep(act, self.cfg.feedback_keys) if self.cfg.substep_feedback else None
    carry, mem, feats = self.core(carry, emb.reshape(b, k, -1), batch['is_first'], prev)
    flat = lambda x: x.reshape((b * k * specs.MACRO,) + x.shape[3:])
    moves = {kk: flat(act[kk]) for kk in specs.MOVEMENT_KEYS}
    logits, _ = self.policy(flat(feats), moves)
    out['movement'] = {kk: v.reshape((b, k, specs.MACRO) + v.shape[1:]) for kk, v in logits.items()}
    mem2 = mem.reshape(b * k, -1)
    out['text_noop'] = self.speak_noop(mem2).reshape(b, k, 2)
    tokens = act['text'].reshape(b * k, -1)
    if text_rows is None or text_rows >= b * k:
      out['text'] = self.speak_logits(mem2, tokens).reshape(b, k, specs.SOLVER_TEXT_LEN, -1)
    else:
      rows = speaking_rows(act['text_noop'], batch['mask'], text_rows)
      out['text'] = self.speak_logits(mem2[rows], tokens[rows])
      out['text_rows'] = rows
    return out, carry

  # --- acting --------------------------------------------------------------------------------
  def observe(self, carry, rgb, text, key, greedy=False, temperature=1.0):
    """One observation for a batch of envs -> (carry, mem [N, M], movement actions [N, 8, ...],
    text_noop logits [N, 2])."""
    n = text.shape[0]
    emb = self.fuse(self.encode_vision(rgb), text)
    if self.cfg.hierarchical and self.cfg.substep_feedback:
      carry, mem = self.memory(carry, emb[:, None], jnp.zeros((n, 1), bool))
      moves = self._act_in_sequence(mem[:, 0], key, greedy, temperature)
      return carry, mem[:, 0], moves, self.speak_noop(mem[:, 0])
    carry, mem, feats = self.core(carry, emb[:, None], jnp.zeros((n, 1), bool))
    d = feats.shape[-1]
    _, moves = self.policy(feats.reshape(n * specs.MACRO, d), None, key, greedy, temperature)
    moves = {kk: v.reshape((n, specs.MACRO) + v.shape[1:]) for kk, v in moves.items()}
    return carry, mem[:, 0], moves, self.speak_noop(mem[:, 0])

  def _act_in_sequence(self, mem, key, greedy, temperature):
    """model.substep_feedback acting: the 8 internal steps one after another, each fed the
    action sampled at the one before -> movement actions [N, 8, ...]."""
    n = mem.shape[0]
    state = lstm_zeros(n, (self.cfg.move_lstm,))
    keys_fed = tuple(self.cfg.feedback_keys)
    prev = {k: jnp.full((n,) + specs.ACTION_SPEC[k][0], _start_id(k), jnp.int32) for k in keys_fed}
    keys = jax.random.split(key, specs.MACRO) if key is not None else [None] * specs.MACRO
    steps = []
    for j in range(specs.MACRO):
      x = jnp.concatenate([mem, self.feedback(prev)], -1)[:, None]
      state, h = self.move_core(state, x, jnp.zeros((n, 1), bool))
      _, a = self.policy(h[:, 0], None, keys[j], greedy, temperature)
      steps.append(a)
      prev = {k: a[k] for k in keys_fed}
    return {k: jnp.stack([a[k] for a in steps], 1) for k in specs.MOVEMENT_KEYS}


def speaking_rows(text_noop, mask, n: int):
  """Flat indices i32[n] into B*K of the macro steps where the solver speaks (valid ones first,
  in order), filled up with silent ones: the rows the language policy must see."""
  speak = ((text_noop == 0) & mask).reshape(-1)
  return jnp.argsort(~speak, stable=True)[:n].astype(jnp.int32)


def frozen_model_cfg(config) -> ml_collections.FrozenConfigDict:
  mcfg = config.model if 'model' in config else config
  return ml_collections.FrozenConfigDict(mcfg)


def compute_dtype(config):
  bf16 = bool(config.train.bf16) if 'train' in config else False
  return jnp.bfloat16 if bf16 else jnp.float32


def build_model(config: ml_collections.ConfigDict) -> MIA:
  """The flax module for `config` (a full experiment config or its `model` sub-config)."""
  from mia_jax.validate import validate_model
  validate_model(config.model if 'model' in config else config)
  return MIA(frozen_model_cfg(config), compute_dtype(config))


def initial_carry(config: ml_collections.ConfigDict, batch_size: int):
  """Zero memory-LSTM state for `batch_size` rows."""
  mcfg = config.model if 'model' in config else config
  return lstm_zeros(batch_size, tuple(mcfg.memory_sizes))
