"""Probe targets on the real Playhouse (small samples): expert >= 95%, random <= 10%.

Slow-marked: compiles the default env's reset and step on the CPU (minutes); the expert and the
random policy share them (one `evaluate` cache), as an evaluation of agent, expert and random
does. The full counts are in benchmarks/bench_probes.py.
"""

import jax
import pytest

from playhouse_mjx import config
from playhouse_mjx import evaluate as ev
from playhouse_mjx import probes

pytestmark = pytest.mark.slow


def test_expert_at_least_95_percent_and_random_at_most_10():
  # default house: on the tiny one the expert's position success was 11/12 and 13/16 in our runs
  # (misses of drops into containers), 97/100 on the default house (benchmarks/results).
  cache = {}
  run = lambda policy: ev.evaluate(policy,
                                   probes.PAPER_PROBES,
                                   episodes=12,
                                   batch_size=12,
                                   env_config=config.default_config(),
                                   progress=False,
                                   key=jax.random.key(0),
                                   cache=cache)
  for name, r in run(ev.expert_policy()).items():
    assert r['success'] >= 0.95, ('expert', name, r)
  for name, r in run(ev.random_policy()).items():
    assert r['success'] <= 0.10, ('random', name, r)
