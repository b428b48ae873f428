"""GIFs are drawn from the episodes the probe evaluation scored (no second rollout)."""
import imageio.v2 as imageio
import jax
import numpy as np
import pytest

from experiments import videos
from playhouse_mjx import config
from playhouse_mjx import evaluate as ev
from playhouse_mjx import probes


@pytest.mark.slow  # minutes of CPU compiles: started first (conftest.py)
def test_gif_of_a_recorded_episode_has_one_frame_per_macro_step(tmp_path):
  cfg = config.tiny_config()
  fast = ev.cpu_compiler_options(0)  # compiles fastest; this test times nothing
  traj, cache = {}, {}
  res = ev.evaluate(ev.random_policy(), ('color',),
                    1,
                    jax.random.key(4),
                    1,
                    cfg,
                    progress=False,
                    outcomes=True,
                    trajectories=traj,
                    record=('color',),
                    compiler_options=fast)
  n = probes.probe_steps('color') // 8 + 1
  assert len(traj['color'].t) == n
  out = videos.write_gif(traj['color'], 'color', cfg, str(tmp_path / 'a.gif'), cache, fast)
  frames = imageio.mimread(out['path'])
  won = bool(res['color']['won'][0])
  assert out['success'] == won and len(frames) == out['frames']
  assert out['frames'] == n or won  # cut a few frames after a success, else the whole episode
  assert frames[0].shape[0] > 72 and np.asarray(frames[1]).std() > 0  # views + caption, not blank
  videos.write_gif(traj['color'], 'color', cfg, str(tmp_path / 'b.gif'), cache, fast)
  assert len(cache) == 1  # one renderer per house switch set, reused
