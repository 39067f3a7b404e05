"""Small Arrow helpers shared by the dataset modules: vectors as fixed-size lists, and one
parquet reader whose errors name the file."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from enquery.errors import InvalidInputError


class DatasetError(InvalidInputError):
    """A dataset file is missing, corrupt, or does not fit what reads it."""


def read_table(path: Path, columns: Sequence[str] = ()) -> pa.Table:
    """A parquet file that must hold ``columns``; errors name the file and what is wrong."""
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise DatasetError(f"{path}: not a readable parquet file ({exc})") from exc
    missing = [c for c in columns if c not in table.column_names]
    if missing:
        raise DatasetError(f"{path}: missing columns {missing} (has {table.column_names})")
    return table


def fixed_size_list(array: np.ndarray) -> pa.Array:
    """(N, D) -> fixed_size_list<dtype>[D]; (N,) -> a plain column."""
    if array.ndim == 1:
        return pa.array(array)
    array = np.ascontiguousarray(array)
    return pa.FixedSizeListArray.from_arrays(pa.array(array.ravel()), array.shape[1])


def column_matrix(table: pa.Table, name: str) -> np.ndarray:
    """A list-typed column as an (N, D) numpy array."""
    col = table.column(name).combine_chunks()
    return col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), -1)
