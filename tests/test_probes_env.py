"""Probe targets on the real Playhouse (small samples): random <= 10%, expert >= 95%.

Slow-marked: each compiles the env's reset and a rollout chunk on the CPU (about a minute or two
of CPU each); the full counts are in benchmarks/bench_probes.py.
"""

import jax
import pytest

from playhouse_mjx import config
from playhouse_mjx import evaluate as ev
from playhouse_mjx import probes

pytestmark = pytest.mark.slow


def test_random_policy_at_most_10_percent():
  res = ev.evaluate(ev.random_policy(),
                    probes.PAPER_PROBES,
                    episodes=12,
                    batch_size=12,
                    env_config=config.tiny_config(),
                    progress=False,
                    key=jax.random.key(0))
  for name, r in res.items():
    assert r['success'] <= 0.10, (name, r)


def test_expert_at_least_95_percent():
  # default house: on the tiny one the expert's position success was 11/12 and 13/16 in our runs
  # (misses of drops into containers), 97/100 on the default house (benchmarks/results).
  res = ev.evaluate(ev.expert_policy(),
                    probes.PAPER_PROBES,
                    episodes=12,
                    batch_size=12,
                    env_config=config.default_config(),
                    progress=False,
                    key=jax.random.key(0))
  for name, r in res.items():
    assert r['success'] >= 0.95, (name, r)
