"""TFRecord files without TensorFlow: the framing `tf.data.TFRecordDataset` reads, and back.

A TFRecord file is a run of records, each `u64 length | u32 masked crc32c(length) | data |
u32 masked crc32c(data)` (little-endian). The writer writes a set's records in this framing too,
so `tfds ... as_dataset()` (tf.data) reads the set while the project itself never imports
TensorFlow; `read` checks both checksums of every record (verify.py uses it on damaged shards).
"""
from __future__ import annotations

import struct
from typing import Iterator, Sequence

import google_crc32c

_MASK_DELTA = 0xa282ead8


def masked_crc(data: bytes) -> int:
  """TFRecord's masked CRC-32C of `data` (the mask keeps a CRC of CRCs from being trivial)."""
  crc = google_crc32c.value(data)
  return (((crc >> 15) | (crc << 17)) + _MASK_DELTA) & 0xffffffff


def frame(record: bytes) -> bytes:
  """One record in TFRecord framing."""
  head = struct.pack('<Q', len(record))
  return b''.join(
      (head, struct.pack('<I', masked_crc(head)), record, struct.pack('<I', masked_crc(record))))


def write(f, records: Sequence[bytes]) -> None:
  """Write `records` to the open binary file `f`."""
  for r in records:
    f.write(frame(r))


def read(path: str) -> Iterator[bytes]:
  """The records of the TFRecord file at `path`; ValueError at a cut or a checksum mismatch."""
  with open(path, 'rb') as f:
    i = 0
    while True:
      head = f.read(12)
      if not head:
        return
      if len(head) < 12:
        raise ValueError(f'record {i}: cut short in its header')
      n, crc = struct.unpack('<QI', head)
      if masked_crc(head[:8]) != crc:
        raise ValueError(f'record {i}: length checksum mismatch')
      data, tail = f.read(n), f.read(4)
      if len(data) < n or len(tail) < 4:
        raise ValueError(f'record {i}: cut short ({len(data)} of {n} bytes)')
      if masked_crc(data) != struct.unpack('<I', tail)[0]:
        raise ValueError(f'record {i}: data checksum mismatch')
      yield data
      i += 1
