"""mia_jax: DeepMind's Multimodal Interactive Agent (MIA) in Flax, trained by BC + CR.

Public API (see docs/architecture.md, "Public API" and "The agent"):
  build_model(config), count_parameters(config), create_train_state(config, key),
  make_train_step(config, axis_name='data'), make_eval_step(config, axis_name),
  parallel.shard_map_step / parallel.pmap_step, make_actor(config),
  data_spec(config), fake_batch(config, key), and trainer.train(config, workdir, make_batches)
  (`from mia_jax import trainer`; not imported by this package).
"""
from mia_jax import parallel
from mia_jax.actor import make_actor
from mia_jax.data import data_spec, example_batch, fake_batch, fake_batches
from mia_jax.model import MIA, build_model, initial_carry
from mia_jax.params import count_parameters
from mia_jax.train_step import (TrainState, create_train_state, make_eval_step, make_optimizer,
                                make_train_step)

__all__ = [
    'MIA', 'TrainState', 'build_model', 'count_parameters', 'create_train_state', 'data_spec',
    'example_batch', 'fake_batch', 'fake_batches', 'initial_carry', 'make_actor', 'make_eval_step',
    'make_optimizer', 'make_train_step', 'parallel'
]
