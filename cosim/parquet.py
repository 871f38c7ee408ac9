"""Columns between numpy and Arrow, and traces written as parts that are readable at every moment.

Numeric columns go through their buffers: ``pa.array`` and ``Array.to_numpy`` import pandas
(0.3 s) to look for pandas types. Missing values are Arrow nulls: NaN in a float column, a given
sentinel in an integer one, ``None`` in a string one.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from cosim.results import PARTS_SUFFIX


def _validity(valid: np.ndarray) -> pa.Buffer | None:
    """An Arrow validity bitmap, or None when every value is valid."""
    return None if valid.all() else pa.py_buffer(np.packbits(valid, bitorder="little"))


def numbers_array(values, type_: pa.DataType, missing=None) -> pa.Array:
    """A numeric or boolean Arrow array from numpy's buffer; NaN (floats) or ``missing``
    (integers) become nulls."""
    if pa.types.is_boolean(type_):
        data = np.asarray(values, dtype=bool)
        valid = np.ones(data.size, bool)
        buf = pa.py_buffer(np.packbits(data, bitorder="little"))
    else:
        data = np.ascontiguousarray(values, dtype=type_.to_pandas_dtype())
        valid = ~np.isnan(data) if pa.types.is_floating(type_) else (
            data != missing if missing is not None else np.ones(data.size, bool))
        buf = pa.py_buffer(data)
    return pa.Array.from_buffers(type_, data.size, [_validity(valid), buf])


def optional_array(values: list, type_: pa.DataType) -> pa.Array:
    """An Arrow array of Python values where ``None`` (and NaN) is null."""
    if pa.types.is_boolean(type_):
        valid = np.array([v is not None for v in values], bool)
        data = np.array([bool(v) if v is not None else False for v in values], bool)
        return pa.Array.from_buffers(type_, len(values), [_validity(valid),
                                                          pa.py_buffer(np.packbits(data, bitorder="little"))])
    if pa.types.is_floating(type_):
        return numbers_array(np.array(values, dtype=float), type_)  # (None -> NaN -> null)
    sentinel = np.iinfo(type_.to_pandas_dtype()).min
    return numbers_array(np.array([sentinel if v is None else v for v in values], dtype=np.int64), type_,
                         missing=sentinel)


def numbers_of(array: pa.Array | pa.ChunkedArray, fill=np.nan) -> np.ndarray:
    """A numeric or boolean Arrow array as numpy from its buffer; nulls become ``fill`` (NaN by
    default, so integer columns with nulls come back as floats unless ``fill`` is an integer)."""
    if isinstance(array, pa.ChunkedArray):
        array = array.combine_chunks() if array.num_chunks != 1 else array.chunk(0)
    start, stop = array.offset, array.offset + len(array)
    is_bool = array.type == pa.bool_()
    data = np.frombuffer(array.buffers()[1], dtype=np.uint8 if is_bool else array.type.to_pandas_dtype())
    out = (np.unpackbits(data, bitorder="little", count=stop)[start:].astype(bool) if is_bool
           else data[start:stop])
    if not array.null_count:
        return out
    bits = np.unpackbits(np.frombuffer(array.buffers()[0], np.uint8), bitorder="little", count=stop)[start:]
    out = out.astype(np.result_type(out.dtype, np.asarray(fill).dtype))
    out[bits == 0] = fill
    return out


def strings(values: list[str | None]) -> pa.Array:
    """A string Arrow array from its offsets and UTF-8 data; None is null."""
    raw = [b"" if s is None else s.encode() for s in values]
    offsets = np.r_[0, np.cumsum([len(b) for b in raw])].astype(np.int32)
    valid = np.array([s is not None for s in values], bool)
    return pa.Array.from_buffers(pa.string(), len(raw), [_validity(valid), pa.py_buffer(offsets),
                                                         pa.py_buffer(b"".join(raw))])


def names_at(names: pa.Array, codes) -> pa.Array:
    """``names[codes]`` as a string array; code -1 (or any negative code) is null.

    Offsets and bytes gathered with numpy: ``Array.take`` imports pyarrow.compute (30 ms).
    """
    codes = np.asarray(codes, dtype=np.int64)
    valid = codes >= 0
    codes = np.where(valid, codes, 0)
    offsets = np.frombuffer(names.buffers()[1], np.int32)[names.offset:names.offset + len(names) + 1]
    data = np.frombuffer(names.buffers()[2] or b"", np.uint8)
    if len(names):
        starts, lengths = offsets[codes], np.diff(offsets)[codes] * valid
    else:
        starts = lengths = np.zeros(codes.size, np.int32)
    out_offsets = np.r_[0, np.cumsum(lengths)].astype(np.int32)
    index = np.arange(out_offsets[-1]) + np.repeat(starts - out_offsets[:-1], lengths)
    return pa.Array.from_buffers(pa.string(), codes.size, [_validity(valid), pa.py_buffer(out_offsets),
                                                           pa.py_buffer(data[index])])


MERGED_ROW_GROUP = 100_000
"""Rows per row group of a merged trace (at least; parts are not split)."""


class PartWriter:
    """A trace written as complete Parquet files ``NAME.parts/part-NNNNNN.parquet``.

    Each part is written under a hidden name and renamed into place, so every file a reader can
    list is whole, whatever happens to this process. ``close(merge=True)`` writes the parts into
    ``NAME.parquet`` (also under a hidden name first) and removes the parts folder; readers
    (``cosim.results``) take the merged file when it is there. Dictionary encoding is used for
    all but the float columns (their values hardly repeat).
    """

    def __init__(self, folder: Path, name: str, schema: pa.Schema) -> None:
        self.folder, self.name, self.schema = Path(folder), name, schema
        self.parts_dir = self.folder / f"{name}{PARTS_SUFFIX}"
        self.parts_dir.mkdir(parents=True, exist_ok=True)
        self._dictionary = [f.name for f in schema if not pa.types.is_floating(f.type)]
        self._count = 0
        self.rows = 0
        self.closed = False

    def write(self, columns: dict[str, pa.Array]) -> None:
        """One part of the schema's columns (Arrow arrays of equal length; none: nothing)."""
        table = pa.Table.from_arrays([columns[f.name] for f in self.schema], schema=self.schema)
        if not table.num_rows:
            return
        final = self.parts_dir / f"part-{self._count:06d}.parquet"
        hidden = self.parts_dir / f".part-{self._count:06d}.{os.getpid()}.tmp"
        pq.write_table(table, hidden, use_dictionary=self._dictionary)
        os.replace(hidden, final)
        self._count += 1
        self.rows += table.num_rows

    def close(self, merge: bool = True) -> None:
        """Stop writing; with ``merge``, the parts become ``NAME.parquet`` (an empty table if none)."""
        if self.closed:
            return
        self.closed = True
        if not merge:
            return
        parts = sorted(self.parts_dir.glob("part-*.parquet"))
        target = self.folder / f"{self.name}.parquet"
        hidden = self.folder / f".{self.name}.{os.getpid()}.tmp"
        with pq.ParquetWriter(hidden, self.schema, use_dictionary=self._dictionary) as writer:
            batch: list[pa.Table] = []
            for part in parts:  # parts gathered into row groups of at least MERGED_ROW_GROUP rows
                batch.append(pq.read_table(part))
                if sum(t.num_rows for t in batch) >= MERGED_ROW_GROUP:
                    writer.write_table(pa.concat_tables(batch))
                    batch = []
            if batch or not parts:
                writer.write_table(pa.concat_tables(batch) if batch else self.schema.empty_table())
        os.replace(hidden, target)
        shutil.rmtree(self.parts_dir, ignore_errors=True)
