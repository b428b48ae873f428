"""Write expert episodes as a TFDS dataset (RLDS layout, sharded ArrayRecord, no TensorFlow).

Layout of `out_dir` (readable with `tfds.builder_from_directory(out_dir).as_data_source()`):
  mia_playhouse-train.array_record-0000j-of-0000N   one shard = `shard_size` kept episodes
  progress.json                                     run arguments + finished shards (resume)
  dataset_info.json, features.json                  written when every shard is done
  stats.json, stats.md                              the Table-1 statistics

Shard j draws candidate episode ids j * stride + 0, 1, ... (stride = shard_size * MAX_TRIES) and
keeps the first `shard_size` the expert solves, so a shard depends only on (seed, j, args): a crash
or Ctrl-C loses at most the shard in progress (files are written to a temp name, then renamed) and
a rerun with the same arguments continues where it stopped.
"""
from __future__ import annotations

import json
import os
from typing import Callable, Sequence

import tensorflow_datasets as tfds

from playhouse_mjx.datasets import features as feat
from playhouse_mjx.datasets import stats as stats_lib

MAX_TRIES = 8  # candidate episodes per kept episode before giving up on a shard
PROGRESS = 'progress.json'
FILE_TEMPLATE = '{DATASET}-{SPLIT}.{FILEFORMAT}-{SHARD_X_OF_Y}'


class DatasetError(ValueError):
  """A bad output/input path or a dataset written by another version or other arguments."""


def shard_name(j: int, n: int) -> str:
  return f'{feat.DATASET_NAME}-{feat.SPLIT}.array_record-{j:05d}-of-{n:05d}'


def write_json(path: str, obj) -> None:
  tmp = path + '.tmp'
  with open(tmp, 'w') as f:
    json.dump(obj, f, indent=1, sort_keys=True)
    f.flush()
    os.fsync(f.fileno())
  os.replace(tmp, path)


def write_records(path: str, records: Sequence[bytes]) -> None:
  from array_record.python.array_record_module import ArrayRecordWriter
  tmp = os.path.join(os.path.dirname(path), '.' + os.path.basename(path) + '.tmp')
  w = ArrayRecordWriter(tmp, 'group_size:1')
  for r in records:
    w.write(r)
  w.close()
  fd = os.open(tmp, os.O_RDONLY)
  try:
    os.fsync(fd)  # on disk before the rename makes it count
  finally:
    os.close(fd)
  os.replace(tmp, path)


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
  if prog.get('version') != feat.VERSION:
    raise DatasetError(f'{out_dir!r} holds a {feat.DATASET_NAME} dataset of version '
                       f"{prog.get('version')!r}; this code writes version {feat.VERSION}. Use a "
                       'new directory (or delete the old one).')
  diff = {k: (prog['args'].get(k), v) for k, v in args.items() if prog['args'].get(k) != v}
  if diff:
    raise DatasetError(f'{out_dir!r} was written with other arguments (field: (on disk, now)) '
                       f'{diff}; rerun with the same arguments to resume or use a new directory')
  return prog


def write_info(out_dir: str,
               shard_lengths: list[int],
               num_bytes: int,
               description: str = '') -> None:
  """Write dataset_info.json/features.json so TFDS can open `out_dir` without TensorFlow."""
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
                                  filetype_suffix='array_record'))
  info.set_splits(tfds.core.SplitDict([split]))
  info.set_file_format('array_record')
  info.write_to_directory(out_dir)


def write_dataset(out_dir: str,
                  generate: Callable[[list[int]], list[tuple[dict, bool]]],
                  *,
                  num_episodes: int,
                  shard_size: int,
                  batch_size: int,
                  args: dict,
                  on_episodes: Callable[[int], None] | None = None) -> dict:
  """Generate and write `num_episodes` kept episodes in shards; resumable. Returns the stats table.

  `generate(ids)` rolls out the candidate episode ids (len = batch_size) -> [(episode, expert_ok)].
  `args` (seed, env, ...) are recorded and must match on resume.
  """
  if num_episodes < 1:
    raise DatasetError(f'--episodes must be >= 1 (got {num_episodes})')
  if shard_size < 1:
    raise DatasetError(f'--shard-size must be >= 1 (got {shard_size})')
  args = dict(args, episodes=int(num_episodes), shard_size=int(shard_size))
  prog = check_out_dir(out_dir, args)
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
    path = os.path.join(out_dir, shard_name(j, n_shards))
    write_records(path, records)
    prog['shards'][str(j)] = {
        'episodes': len(kept),
        'dropped': dropped,
        'bytes': os.path.getsize(path),
        'episode_ids': [int(ep['episode_metadata']['episode_id']) for ep in kept],
        'summaries': [stats_lib.episode_summary(ep['episode_metadata']) for ep in kept]
    }
    write_json(os.path.join(out_dir, PROGRESS), prog)
    if on_episodes:
      on_episodes(len(kept))
  return finalize(out_dir, prog)


def finalize(out_dir: str, prog: dict) -> dict:
  """Write the TFDS metadata and the statistics table once every shard is on disk."""
  shards = [prog['shards'][str(j)] for j in range(len(prog['shards']))]
  num_bytes = sum(s['bytes'] for s in shards)
  write_info(out_dir, [s['episodes'] for s in shards],
             num_bytes,
             description=f"MIA Playhouse expert demonstrations, args={prog['args']}")
  summaries = [x for s in shards for x in s['summaries']]
  t = stats_lib.table(summaries, dropped=sum(s['dropped'] for s in shards), num_bytes=num_bytes)
  t['args'] = prog['args']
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


def open_dataset(path: str, decoders=None, raw: bool = False):
  """Open a written dataset as a TFDS ArrayRecord data source (random access, no TF).

  `raw=True` gives the records' serialized bytes (see `features.parser()` for fast parsing).
  """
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
  if info.get('name') != feat.DATASET_NAME or info.get('version') != feat.VERSION:
    raise DatasetError(
        f"{path!r} holds dataset {info.get('name')!r} version "
        f"{info.get('version')!r}; this code reads {feat.DATASET_NAME!r} version "
        f'{feat.VERSION}. Regenerate it with `python -m playhouse_mjx.datasets.generate`.')
  builder = tfds.builder_from_directory(path)
  if raw:
    return builder.as_data_source(split=feat.SPLIT,
                                  deserialize_method=tfds.decode.DeserializeMethod.RAW_BYTES)
  return builder.as_data_source(split=feat.SPLIT, decoders=decoders)


__all__ = [
    'DatasetError', 'write_dataset', 'open_dataset', 'finalize', 'episode_table', 'check_out_dir',
    'shard_name'
]
