"""Check a written data set's shards, and set damaged ones aside so that generation writes them again.

A shard depends only on (seed, shard index, generation arguments) (`writer.write_dataset`), so a
damaged shard is mended by moving it aside, dropping it from progress.json and rerunning the set's
generate command with the same arguments: the rewritten set equals an undamaged one episode for
episode. `check` reads every record of every file format the set holds (array_record verifies
each chunk's checksum; TFRecord's two checksums per record are checked too) or, with `read=False`,
compares only presence, sizes and counts with progress.json (instant at any size).
"""
from __future__ import annotations

import json
import os
import shutil

from playhouse_mjx.datasets import tfrecord, writer

DAMAGED_DIR = '.damaged'  # where set_aside moves damaged shards (never deleted)
FULL_READ_MB = 256  # sets up to this size are read in full on every training start (~3 s)


def _progress(out_dir: str) -> dict:
  path = os.path.join(out_dir, writer.PROGRESS)
  if not os.path.exists(path):
    raise writer.DatasetError(f'{out_dir!r} holds no {writer.PROGRESS}: not a data set written '
                              'by playhouse_mjx.datasets (nothing to check)')
  with open(path) as f:
    return json.load(f)


def _n_shards(prog: dict) -> int:
  a = prog['args']
  return -(-int(a['episodes']) // int(a['shard_size']))


def set_bytes(out_dir: str) -> int:
  """Bytes of the set's finished shards in every format it holds, as progress.json records them."""
  prog = _progress(out_dir)
  keys = [writer.SIZE_KEY[f] for f in writer.set_file_formats(prog)]
  return sum(int(s[k]) for s in prog['shards'].values() for k in keys)


def _read_problem(path: str, want: int, file_format: str = 'array_record') -> str | None:
  if file_format == 'tfrecord':
    try:
      n = sum(1 for _ in tfrecord.read(path))
    except ValueError as e:
      return f'corrupted ({e})'
    return None if n == want else f'{n} records, {want} written'
  from array_record.python.array_record_module import ArrayRecordReader
  try:
    r = ArrayRecordReader(path)
    try:
      n = r.num_records()
      if n != want:
        return f'{n} records, {want} written'
      r.read_all()
    finally:
      r.close()
  except RuntimeError as e:  # riegeli: "Corrupted Riegeli/records file: chunk data hash mismatch"
    msg = str(e).split(': ', 1)[-1].split(' (')[0].split(';')[0]
    return f'corrupted ({msg})'
  return None


def check(out_dir: str, read: bool = True) -> list[dict]:
  """Damaged shards of the set at `out_dir`: [{'shard', 'path', 'reason'}] ([] when intact).

  Shards not yet written (an unfinished generation) are not damage: rerunning generate writes
  them. The finished set's dataset_info.json must list the shards progress.json does."""
  prog = _progress(out_dir)
  n = _n_shards(prog)
  out = []
  for j in range(n):
    s = prog['shards'].get(str(j))
    if s is None:
      continue
    for fmt in writer.set_file_formats(prog):
      path = os.path.join(out_dir, writer.shard_name(j, n, fmt))
      size = int(s[writer.SIZE_KEY[fmt]])
      reason = None
      if not os.path.exists(path):
        reason = 'missing'
      elif os.path.getsize(path) != size:
        reason = f'{os.path.getsize(path):,} bytes, {size:,} written'
      elif read:
        reason = _read_problem(path, int(s['episodes']), fmt)
      if reason:
        out.append({'shard': j, 'path': path, 'reason': reason})
  info_path = os.path.join(out_dir, 'dataset_info.json')
  if os.path.exists(info_path) and not out:
    with open(info_path) as f:
      info = json.load(f)
    lengths = [int(x) for sp in info.get('splits', []) for x in sp.get('shardLengths', [])]
    want = [int(prog['shards'][str(j)]['episodes']) for j in range(n) if str(j) in prog['shards']]
    if lengths != want:
      out.append({
          'shard': None,
          'path': info_path,
          'reason': f'shard lengths {lengths} differ from progress.json {want}'
      })
  return out


def describe(damaged: list[dict]) -> str:
  """One line per damaged shard (or metadata file) of `check`, for error messages."""
  return '\n'.join(f"  shard {d['shard']} ({d['path']}): {d['reason']}"
                   if d['shard'] is not None else f"  {d['path']}: {d['reason']}" for d in damaged)


def set_aside(out_dir: str, damaged: list[dict]) -> str:
  """Move the damaged shards to OUT_DIR/.damaged/ and drop them (and the finished set's metadata)
  from the set, so that rerunning its generate command writes just those again. -> that folder."""
  prog = _progress(out_dir)
  aside = os.path.join(out_dir, DAMAGED_DIR)
  os.makedirs(aside, exist_ok=True)
  for d in damaged:
    if d['shard'] is not None:
      prog['shards'].pop(str(d['shard']), None)
    if os.path.exists(d['path']):
      shutil.move(d['path'], os.path.join(aside, os.path.basename(d['path'])))
  writer.write_json(os.path.join(out_dir, writer.PROGRESS), prog)
  for name in ('dataset_info.json', 'features.json'):  # the set reads as unfinished until mended
    if os.path.exists(os.path.join(out_dir, name)):
      os.remove(os.path.join(out_dir, name))
  return aside
