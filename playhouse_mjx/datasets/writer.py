"""Write expert episodes as a TFDS dataset (RLDS layout, sharded ArrayRecord + TFRecord, no TF).

Layout of `out_dir` (`tfds.builder_from_directory(out_dir)`: `.as_data_source()` reads the
ArrayRecord shards, random access without TensorFlow; `.as_dataset()` the TFRecord ones, tf.data):
  mia_playhouse-train.array_record-0000j-of-0000N   one shard = `shard_size` kept episodes
  mia_playhouse-train.tfrecord-0000j-of-0000N       the same records (when `file_formats` has it)
  progress.json                                     run arguments + finished shards (resume)
  dataset_info.json, features.json                  written when every shard is done
  stats.json, stats.md                              the Table-1 statistics

Shard j draws candidate episode ids j * stride + 0, 1, ... (stride = shard_size * MAX_TRIES) and
keeps the first `shard_size` the expert solves, so a shard depends only on (seed, j, args): a crash
or Ctrl-C loses at most the shard in progress (each file is written to a temp name, then renamed;
the shard counts once progress.json lists it, after both) and a rerun with the same arguments
continues where it stopped. With both formats, dataset_info.json names TFRecord as the file format
and ArrayRecord as its alternative (`alternative_file_formats`): `as_dataset()` reads the main
format only, `as_data_source()` picks a random-access one.
"""
from __future__ import annotations

import json
import os
from typing import Callable, Sequence

import tensorflow_datasets as tfds

from playhouse_mjx.datasets import features as feat
from playhouse_mjx.datasets import stats as stats_lib
from playhouse_mjx.datasets import tfrecord

MAX_TRIES = 8  # candidate episodes per kept episode before giving up on a shard
PROGRESS = 'progress.json'
FILE_TEMPLATE = '{DATASET}-{SPLIT}.{FILEFORMAT}-{SHARD_X_OF_Y}'
# File formats a set can hold. ArrayRecord is always written: the loader reads it (random access).
FILE_FORMATS = ('array_record', 'tfrecord')
# progress.json's per-shard key of each format's file size ('bytes': the ArrayRecord shard's).
SIZE_KEY = {'array_record': 'bytes', 'tfrecord': 'tfrecord_bytes'}


class DatasetError(ValueError):
  """A bad output/input path or a dataset written by another version or other arguments."""


def check_file_formats(file_formats) -> tuple[str, ...]:
  """The formats to write, in FILE_FORMATS order; DatasetError saying what is wrong otherwise."""
  given = [file_formats] if isinstance(file_formats, str) else list(file_formats)
  bad = [f for f in given if f not in FILE_FORMATS]
  if bad or 'array_record' not in given or len(set(given)) != len(given):
    raise DatasetError(
        f'file formats {tuple(given)!r}: give ArrayRecord alone or with TFRecord, each once: '
        "('array_record', 'tfrecord') (tf.data can read the set too) or ('array_record',) "
        '(less disk: the TFRecord copy is uncompressed; the loader and as_data_source() read '
        'ArrayRecord)')
  return tuple(f for f in FILE_FORMATS if f in given)


def set_file_formats(prog: dict) -> tuple[str, ...]:
  """The formats a set's progress.json says it holds (version 1.0.0 sets: ArrayRecord only)."""
  return tuple(prog['args'].get('file_formats', ('array_record',)))


def shard_name(j: int, n: int, file_format: str = 'array_record') -> str:
  return f'{feat.DATASET_NAME}-{feat.SPLIT}.{file_format}-{j:05d}-of-{n:05d}'


def write_json(path: str, obj) -> None:
  tmp = path + '.tmp'
  with open(tmp, 'w') as f:
    json.dump(obj, f, indent=1, sort_keys=True)
    f.flush()
    os.fsync(f.fileno())
  os.replace(tmp, path)


def _tmp(path: str) -> str:
  return os.path.join(os.path.dirname(path), '.' + os.path.basename(path) + '.tmp')


def _commit(tmp: str, path: str) -> None:
  fd = os.open(tmp, os.O_RDONLY)
  try:
    os.fsync(fd)  # on disk before the rename makes it count
  finally:
    os.close(fd)
  os.replace(tmp, path)


def write_records(path: str, records: Sequence[bytes]) -> None:
  """`records` as one ArrayRecord file (one record per chunk: random access), atomically."""
  from array_record.python.array_record_module import ArrayRecordWriter
  tmp = _tmp(path)
  w = ArrayRecordWriter(tmp, 'group_size:1')
  for r in records:
    w.write(r)
  w.close()
  _commit(tmp, path)


def write_tfrecords(path: str, records: Sequence[bytes]) -> None:
  """`records` as one TFRecord file (what tf.data reads), atomically; no TensorFlow needed."""
  tmp = _tmp(path)
  with open(tmp, 'wb') as f:
    tfrecord.write(f, records)
  _commit(tmp, path)


WRITERS = {'array_record': write_records, 'tfrecord': write_tfrecords}


def check_out_dir(out_dir: str, args: dict) -> dict | None:
  """Validate `out_dir` for writing; returns the existing progress (resume) or None (fresh)."""
  if os.path.exists(out_dir) and not os.path.isdir(out_dir):
    raise DatasetError(
        f'--out {out_dir!r} is a file; give a directory (new or from an earlier run)')
  parent = os.path.dirname(os.path.abspath(out_dir))
  if not os.path.isdir(parent):
    raise DatasetError(f'--out {out_dir!r}: parent directory {parent!r} does not exist')
  if not os.path.isdir(out_dir):
    return None
  path = os.path.join(out_dir, PROGRESS)
  if not os.path.exists(path):
    if any(not n.startswith('.') for n in os.listdir(out_dir)):
      raise DatasetError(f'--out {out_dir!r} is not empty and holds no {PROGRESS}: not a '
                         f'{feat.DATASET_NAME} dataset directory; pick a new or empty directory')
    return None
  with open(path) as f:
    prog = json.load(f)
  old = prog.get('version') != feat.VERSION
  if old and not (prog.get('version') in feat.READ_VERSIONS and is_finished(out_dir, prog)):
    raise DatasetError(f'{out_dir!r} holds an unfinished {feat.DATASET_NAME} dataset of version '
                       f"{prog.get('version')!r}; this code writes version {feat.VERSION} and "
                       'cannot finish it. Use a new directory (or delete the old one).')
  # A finished set of an older version is kept as it is (it trains as it is); keys recorded
  # only since then are not compared.
  diff = {
      k: (prog['args'].get(k), v)
      for k, v in args.items()
      if prog['args'].get(k) != v and not (old and k not in prog['args'])
  }
  if diff:
    raise DatasetError(f'{out_dir!r} was written with other arguments (field: (on disk, now)) '
                       f'{diff}; rerun with the same arguments to resume or use a new directory')
  return prog


def is_finished(out_dir: str, prog: dict) -> bool:
  """Every shard of the set is written and its TFDS metadata is there."""
  a = prog['args']
  n = -(-int(a['episodes']) // int(a['shard_size']))
  return (all(str(j) in prog['shards'] for j in range(n)) and
          os.path.exists(os.path.join(out_dir, 'dataset_info.json')))


def write_info(out_dir: str,
               shard_lengths: list[int],
               num_bytes: int,
               description: str = '',
               file_formats: Sequence[str] = ('array_record',)) -> None:
  """Write dataset_info.json/features.json so TFDS can open `out_dir` without TensorFlow.

  With TFRecord among `file_formats` it is the main format (`as_dataset()` reads only that one)
  and ArrayRecord the alternative (`as_data_source()` takes it)."""
  formats = check_file_formats(file_formats)
  main = 'tfrecord' if 'tfrecord' in formats else 'array_record'
  ident = tfds.core.dataset_info.DatasetIdentity(name=feat.DATASET_NAME,
                                                 version=tfds.core.Version(feat.VERSION),
                                                 data_dir=out_dir,
                                                 module_name='playhouse_mjx.datasets')
  info = tfds.core.DatasetInfo(builder=ident,
                               description=description,
                               features=feat.episode_features())
  split = tfds.core.SplitInfo(name=feat.SPLIT,
                              shard_lengths=list(shard_lengths),
                              num_bytes=int(num_bytes),
                              filename_template=tfds.core.ShardedFileTemplate(
                                  data_dir=out_dir,
                                  template=FILE_TEMPLATE,
                                  dataset_name=feat.DATASET_NAME,
                                  split=feat.SPLIT,
                                  filetype_suffix=main))
  info.set_splits(tfds.core.SplitDict([split]))
  info.set_file_format(main)
  for f in formats:
    if f != main:
      info.add_alternative_file_format(f)
  info.write_to_directory(out_dir)


def write_dataset(out_dir: str,
                  generate: Callable[[list[int]], list[tuple[dict, bool]]],
                  *,
                  num_episodes: int,
                  shard_size: int,
                  batch_size: int,
                  args: dict,
                  file_formats: Sequence[str] = FILE_FORMATS,
                  on_episodes: Callable[[int], None] | None = None) -> dict:
  """Generate and write `num_episodes` kept episodes in shards; resumable. Returns the stats table.

  `generate(ids)` rolls out the candidate episode ids (len = batch_size) -> [(episode, expert_ok)].
  `args` (seed, env, ...) and `file_formats` (see FILE_FORMATS) are recorded and must match on
  resume. A finished set of an older readable version is left as it is (its table returned).
  """
  if num_episodes < 1:
    raise DatasetError(f'--episodes must be >= 1 (got {num_episodes})')
  if shard_size < 1:
    raise DatasetError(f'--shard-size must be >= 1 (got {shard_size})')
  formats = check_file_formats(file_formats)
  args = run_args(args, num_episodes, shard_size, formats)
  prog = check_out_dir(out_dir, args)
  if prog is not None and prog['version'] != feat.VERSION:
    with open(os.path.join(out_dir, 'stats.json')) as f:
      return json.load(f)
  os.makedirs(out_dir, exist_ok=True)
  n_shards = -(-num_episodes // shard_size)
  if prog is None:
    prog = {'version': feat.VERSION, 'args': args, 'shards': {}}
    write_json(os.path.join(out_dir, PROGRESS), prog)
  stride = shard_size * MAX_TRIES
  features = feat.episode_features()
  for j in range(n_shards):
    if str(j) in prog['shards']:
      continue
    need = min(shard_size, num_episodes - j * shard_size)
    kept, dropped, nxt = [], 0, j * stride
    while len(kept) < need:
      if nxt >= (j + 1) * stride:
        raise RuntimeError(f'shard {j}: the expert failed {dropped} of {nxt - j * stride} '
                           'episodes; fix the expert or the config (too hard to solve)')
      ids = list(range(nxt, nxt + batch_size))
      nxt += batch_size
      for ep, ok in generate(ids):
        if len(kept) == need:
          break
        if ok:
          kept.append(ep)
        else:
          dropped += 1
    records = [features.serialize_example(ep) for ep in kept]
    entry = {'episodes': len(kept), 'dropped': dropped}
    for f in formats:  # the same records in each format; the shard counts once all are there
      path = os.path.join(out_dir, shard_name(j, n_shards, f))
      WRITERS[f](path, records)
      entry[SIZE_KEY[f]] = os.path.getsize(path)
    prog['shards'][str(j)] = dict(
        entry,
        episode_ids=[int(ep['episode_metadata']['episode_id']) for ep in kept],
        summaries=[stats_lib.episode_summary(ep['episode_metadata']) for ep in kept])
    write_json(os.path.join(out_dir, PROGRESS), prog)
    if on_episodes:
      on_episodes(len(kept))
  return finalize(out_dir, prog)


def run_args(args: dict, episodes: int, shard_size: int, file_formats: Sequence[str]) -> dict:
  """The arguments progress.json records (and a resume must repeat)."""
  return dict(args,
              episodes=int(episodes),
              shard_size=int(shard_size),
              file_formats=list(check_file_formats(file_formats)))


def finalize(out_dir: str, prog: dict) -> dict:
  """Write the TFDS metadata and the statistics table once every shard is on disk.

  The table's bytes (and dataset_info's) count the ArrayRecord shards: one copy of the data."""
  shards = [prog['shards'][str(j)] for j in range(len(prog['shards']))]
  num_bytes = sum(s['bytes'] for s in shards)
  write_info(out_dir, [s['episodes'] for s in shards],
             num_bytes,
             description=f"MIA Playhouse expert demonstrations, args={prog['args']}",
             file_formats=set_file_formats(prog))
  summaries = [x for s in shards for x in s['summaries']]
  t = stats_lib.table(summaries, dropped=sum(s['dropped'] for s in shards), num_bytes=num_bytes)
  t['args'] = prog['args']
  t['file_bytes'] = {  # what each format takes on disk (`bytes` above: the ArrayRecord copy)
      f: sum(int(s[SIZE_KEY[f]]) for s in shards) for f in set_file_formats(prog)
  }
  write_json(os.path.join(out_dir, 'stats.json'), t)
  with open(os.path.join(out_dir, 'stats.md'), 'w') as f:
    f.write(stats_lib.to_markdown(t))
  return t


def episode_table(out_dir: str) -> list[dict]:
  """Per-episode summaries in dataset order (index = record index), read from progress.json."""
  with open(os.path.join(out_dir, PROGRESS)) as f:
    prog = json.load(f)
  out = []
  for j in range(len(prog['shards'])):
    s = prog['shards'][str(j)]
    for eid, summ in zip(s['episode_ids'], s['summaries']):
      out.append(dict(summ, episode_id=eid, shard=j))
  return out


def dataset_version(path: str) -> str:
  """The version of the finished set at `path` (one of features.READ_VERSIONS); DatasetError with
  the way out otherwise."""
  if not os.path.isdir(path):
    raise DatasetError(f'dataset path {path!r} does not exist or is not a directory')
  info_path = os.path.join(path, 'dataset_info.json')
  if not os.path.exists(info_path):
    hint = (' (generation unfinished: rerun the same generate command to complete it)'
            if os.path.exists(os.path.join(path, PROGRESS)) else '')
    raise DatasetError(f'{path!r} holds no dataset_info.json: not a finished '
                       f'{feat.DATASET_NAME} dataset{hint}')
  with open(info_path) as f:
    info = json.load(f)
  if info.get('name') != feat.DATASET_NAME or info.get('version') not in feat.READ_VERSIONS:
    raise DatasetError(f"{path!r} holds dataset {info.get('name')!r} version "
                       f"{info.get('version')!r}; this code reads {feat.DATASET_NAME!r} versions "
                       f"{', '.join(feat.READ_VERSIONS)}. Write it again in a new directory with "
                       '`python -m playhouse_mjx.datasets.generate` (or experiments.generate).')
  return info['version']


def open_dataset(path: str, decoders=None, raw: bool = False):
  """Open a written dataset as a TFDS ArrayRecord data source (random access, no TF).

  `raw=True` gives the records' serialized bytes (`features.parser(version)` parses them fast).
  """
  dataset_version(path)
  builder = tfds.builder_from_directory(path)
  kw = {'split': feat.SPLIT, 'file_format': 'array_record'}
  if raw:
    return builder.as_data_source(deserialize_method=tfds.decode.DeserializeMethod.RAW_BYTES, **kw)
  return builder.as_data_source(decoders=decoders, **kw)


__all__ = [
    'DatasetError', 'write_dataset', 'open_dataset', 'dataset_version', 'finalize', 'episode_table',
    'check_out_dir', 'check_file_formats', 'shard_name', 'FILE_FORMATS'
]
