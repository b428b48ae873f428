"""Small building blocks shared by the MIA model: MLP, LSTM stack, transformer blocks.

All modules take a compute `dtype` (bf16 on accelerators) and keep parameters in float32; LSTM
cell states are kept in float32 so long unrolls stay stable in bf16.
"""
from __future__ import annotations

from typing import Any, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

Dtype = Any


class MLP(nn.Module):
  """Dense -> gelu -> ... -> Dense(out). `hidden` may be empty (a single linear layer)."""
  hidden: Sequence[int]
  out: int
  dtype: Dtype = jnp.float32

  @nn.compact
  def __call__(self, x):
    for i, h in enumerate(self.hidden):
      x = nn.gelu(nn.Dense(h, dtype=self.dtype, name=f'dense_{i}')(x))
    return nn.Dense(self.out, dtype=self.dtype, name='out')(x)


class Embed(nn.Module):
  """Embedding table [num, features] (the parameter layout of `flax.linen.Embed`), float32.

  Why not `nn.Embed`: under bf16 it gathers from a bf16 copy of the table, so its gradient is a
  bf16 scatter-add, and where ids repeat (the pad id 0 fills most setter utterances) that
  serialises: 150 of the baseline's 267 ms per step on an H100 (2026-12-16). Here the gather reads
  the float32 table (its gradient scatter-adds in float32), or, with `onehot=True`, the lookup is
  a one-hot matmul (no scatter at all). Both took 0.096-0.097 s per baseline step on an H200
  (benchmarks/results/train_step_h200.jsonl); the gather compiles faster and costs
  no extra FLOPs on a CPU, so it is the default.
  """
  num: int
  features: int
  dtype: Dtype = jnp.float32
  onehot: bool = False

  @nn.compact
  def __call__(self, ids):
    table = self.param('embedding',
                       nn.initializers.variance_scaling(1.0, 'fan_in', 'normal', out_axis=0),
                       (self.num, self.features))
    if self.onehot:
      return jax.nn.one_hot(ids, self.num, dtype=self.dtype) @ table.astype(self.dtype)
    return jnp.take(table, ids, axis=0).astype(self.dtype)


class LSTMCell(nn.Module):
  """One LSTM layer with a single fused gate matmul over concat(x, h)."""
  size: int
  dtype: Dtype = jnp.float32

  @nn.compact
  def __call__(self, carry, x):
    c, h = carry
    z = nn.Dense(4 * self.size, dtype=self.dtype, name='gates')(jnp.concatenate(
        [x.astype(self.dtype), h.astype(self.dtype)], -1)).astype(jnp.float32)
    i, f, g, o = jnp.split(z, 4, axis=-1)
    c = jax.nn.sigmoid(f + 1.0) * c + jax.nn.sigmoid(i) * jnp.tanh(g)
    h = jax.nn.sigmoid(o) * jnp.tanh(c)
    return (c, h), h


def lstm_zeros(batch: int, sizes: Sequence[int]):
  """Zero state of an LSTM stack: a tuple of (c, h) per layer, float32 [batch, size]."""
  return tuple(
      (jnp.zeros((batch, s), jnp.float32), jnp.zeros((batch, s), jnp.float32)) for s in sizes)


class _StackStep(nn.Module):
  """One time step of a stacked LSTM with an optional per-row reset before the step."""
  sizes: Sequence[int]
  dtype: Dtype = jnp.float32

  @nn.compact
  def __call__(self, carry, inputs):
    x, reset = inputs
    keep = (1.0 - reset.astype(jnp.float32))[:, None]
    new = []
    for i, s in enumerate(self.sizes):
      c, h = carry[i]
      (c, h), x = LSTMCell(s, self.dtype, name=f'layer_{i}')((c * keep, h * keep), x)
      new.append((c, h))
    return tuple(new), x


class LSTMStack(nn.Module):
  """Stacked LSTM unrolled over axis 1 of `xs` [B, T, D]; `resets` [B, T] zero the state first.

  The same parameters serve a T=1 call (acting) and a T=K call (training).
  """
  sizes: Sequence[int]
  dtype: Dtype = jnp.float32

  @nn.compact
  def __call__(self, carry, xs, resets):
    scan = nn.scan(_StackStep,
                   variable_broadcast='params',
                   split_rngs={'params': False},
                   in_axes=1,
                   out_axes=1)
    return scan(self.sizes, self.dtype, name='scan')(carry, (xs, resets))


class Attention(nn.Module):
  """Multi-head attention of queries `xq` over keys/values `xkv`, with a boolean key mask."""
  width: int
  heads: int
  dtype: Dtype = jnp.float32

  @nn.compact
  def __call__(self, xq, xkv, mask):
    """xq [N, Q, W], xkv [N, S, W], mask bool broadcastable to [N, heads, Q, S]."""
    hd = self.width // self.heads
    dense = lambda n: nn.DenseGeneral((self.heads, hd), dtype=self.dtype, name=n)
    q, k, v = dense('query')(xq), dense('key')(xkv), dense('value')(xkv)
    logits = jnp.einsum('nqhd,nshd->nhqs', q, k).astype(jnp.float32) / jnp.sqrt(hd)
    logits = jnp.where(mask, logits, -1e9)
    w = jax.nn.softmax(logits, axis=-1).astype(self.dtype)
    out = jnp.einsum('nhqs,nshd->nqhd', w, v)
    return nn.DenseGeneral(self.width, axis=(-2, -1), dtype=self.dtype, name='out')(out)


class Block(nn.Module):
  """Pre-LayerNorm transformer block. Queries attend to concat(extra_kv, queries) when
  `extra_kv` is given (the multi-modal transformer's visual keys/values), else to themselves."""
  width: int
  heads: int
  mlp_ratio: int = 4
  dtype: Dtype = jnp.float32

  @nn.compact
  def __call__(self, x, mask, extra_kv=None):
    y = nn.LayerNorm(dtype=self.dtype, name='ln_attn')(x)
    kv = y if extra_kv is None else jnp.concatenate(
        [nn.LayerNorm(dtype=self.dtype, name='ln_kv')(extra_kv), y], axis=1)
    x = x + Attention(self.width, self.heads, self.dtype, name='attn')(y, kv, mask)
    y = nn.LayerNorm(dtype=self.dtype, name='ln_mlp')(x)
    return x + MLP((self.width * self.mlp_ratio,), self.width, self.dtype, name='mlp')(y)
