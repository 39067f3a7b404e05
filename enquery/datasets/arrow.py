"""Small Arrow helpers shared by the dataset modules: vectors as fixed-size lists."""

from __future__ import annotations

import numpy as np
import pyarrow as pa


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
