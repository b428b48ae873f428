"""ResNet visual encoder: 4 stages with strides (1, 1, 2, 2), 3x3 kernels, 20 conv layers.

Each stage is one (strided) 3x3 conv followed by `blocks_per_stage` residual blocks of two 3x3
convs (1 + 2*2 = 5 convs per stage with the default 2 blocks, 20 in all). 96x72x3 -> 24x18xC;
a per-position linear projection then maps C to the transformer width (512): the paper's
24x18x512 output. With strides (2, 2, 2, 2) (the `low_res` ablation) the output is 6x5.
"""
from __future__ import annotations

from typing import Any, Sequence

import flax.linen as nn
import jax.numpy as jnp


class ResNet(nn.Module):
  channels: Sequence[int] = (32, 64, 128, 256)
  strides: Sequence[int] = (1, 1, 2, 2)
  blocks_per_stage: int = 2
  out_width: int = 512
  dtype: Any = jnp.float32

  @nn.compact
  def __call__(self, rgb):
    """rgb uint8 [N, H, W, 3] -> float [N, H', W', out_width]."""
    x = rgb.astype(self.dtype) * (1.0 / 255.0) - 0.5
    conv = lambda c, s, n: nn.Conv(c, (3, 3), (s, s), padding='SAME', dtype=self.dtype, name=n)
    for i, (c, s) in enumerate(zip(self.channels, self.strides)):
      x = conv(c, s, f'stage{i}_in')(x)
      for j in range(self.blocks_per_stage):
        y = conv(c, 1, f'stage{i}_block{j}_a')(nn.relu(x))
        x = x + conv(c, 1, f'stage{i}_block{j}_b')(nn.relu(y))
    x = nn.relu(x)
    return nn.Dense(self.out_width, dtype=self.dtype, name='proj')(x)
