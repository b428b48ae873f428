"""Demonstration datasets: expert rollouts, TFDS/RLDS episodes on disk, the loader, the stream.

Modules (import them directly; this package imports nothing heavy):
  rollout   jit(vmap(scan)) of expert + env -> RLDS episode dicts (failed episodes flagged)
  features  the on-disk FeaturesDict (RLDS layout, Tensor features, zlib frames)
  writer    sharded, resumable writer (ArrayRecord + TFRecord); `open_dataset`; `episode_table`
  tfrecord  TFRecord framing without TensorFlow (the copy tf.data reads)
  stats     the Table-1 statistics
  loader    `Loader`: random windows of K macro steps from disk, exact resume
  stream    `Stream`: the same batches generated on the accelerator inside jit
  splits    data fractions, base data, transfer sets in hours of play
  generate  the CLI (`python -m playhouse_mjx.datasets.generate --help`)
  fake      a fake env/expert with the real interfaces, for tests
"""
