"""Reading a recording back (needs ``rerun-sdk[catalog]``, installed by the ``test`` extra)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray


def read_columns(path: str | Path, entities: list[str], index: str = "step") -> dict[str, NDArray[np.float64]]:
    """Per entity, its scalars at every ``index`` value, shape ``(n_rows, width)``.

    Rows are sorted by ``index``; the array of ``index`` values is under the key ``index``.
    """
    import rerun as rr

    with rr.server.Server(datasets={"ds": [str(path)]}) as server:
        client = server.client()  # keep client and dataset alive while reading
        dataset = client.get_dataset("ds")
        selection = dataset.filter_contents(list(entities))  # static geometry would repeat on every row
        frame = selection.reader(index=index).to_pandas()
    frame = frame.sort_values(index)
    out: dict[str, NDArray[np.float64]] = {"index": frame[index].to_numpy()}
    for entity in entities:
        column = frame[f"{entity}:Scalars:scalars"]
        out[entity] = np.array([np.asarray(v, dtype=float) if v is not None else np.array([np.nan]) for v in column])
    return out
