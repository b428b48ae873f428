"""Analytic FLOP count of a jitted function: matmul + convolution FLOPs read off its jaxpr.

Counts 2 * (output elements) * (contraction size) for every dot_general and conv, multiplying
by scan trip counts and recursing into sub-jaxprs (jit, remat, custom_vjp, shard_map, ...).
Elementwise ops are ignored (they are a small share for this model). Used by the benchmark to
compute model FLOPs utilisation next to XLA's own cost analysis (which counts a while loop's
body once, i.e. undercounts the LSTM scans).
"""
from __future__ import annotations

import math

import jax
from jax.extend import core as jcore


def _sub_jaxprs(eqn):
  for v in eqn.params.values():
    for x in (v if isinstance(v, (tuple, list)) else (v,)):
      if isinstance(x, jcore.ClosedJaxpr):
        yield x.jaxpr
      elif isinstance(x, jcore.Jaxpr):
        yield x


def jaxpr_flops(jaxpr) -> float:
  total = 0.0
  for eqn in jaxpr.eqns:
    name = eqn.primitive.name
    if name == 'dot_general':
      (lc, _), _ = eqn.params['dimension_numbers']
      lhs = eqn.invars[0].aval.shape
      out = eqn.outvars[0].aval.shape
      total += 2.0 * math.prod(out) * math.prod(lhs[d] for d in lc)
    elif name == 'conv_general_dilated':
      rhs = eqn.invars[1].aval.shape
      out = eqn.outvars[0].aval.shape
      dn = eqn.params['dimension_numbers']
      rspec = dn.rhs_spec  # (out feature, in feature, spatial...)
      k = math.prod(rhs[d] for d in rspec[2:]) * rhs[rspec[1]]
      total += 2.0 * math.prod(out) * k
    else:
      mult = eqn.params.get('length', 1) if name == 'scan' else 1
      for sub in _sub_jaxprs(eqn):
        total += mult * jaxpr_flops(sub)
  return total


def count_flops(fn, *args) -> float:
  """Matmul+conv FLOPs of one call of `fn(*args)` (args may be ShapeDtypeStructs)."""
  return jaxpr_flops(jax.make_jaxpr(fn)(*args).jaxpr)
