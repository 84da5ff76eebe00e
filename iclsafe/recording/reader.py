"""Reading a recording back (needs ``rerun-sdk[catalog]``, installed by the ``test`` extra)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ConfigurationError


def read_columns(path: str | Path, entities: list[str], index: str = "step") -> dict[str, NDArray[np.float64]]:
    """Per entity, its scalars at every ``index`` value, shape ``(n_rows, width)``.

    Rows are sorted by ``index``; the array of ``index`` values is under the key ``index``.

    Raises:
        ConfigurationError: rerun's catalog extra (``datafusion``), which reading back needs, is not installed.
    """
    import rerun as rr

    try:
        import datafusion  # noqa: F401 - rerun's catalog client needs it
    except ImportError:
        raise ConfigurationError(
            "reading a recording back needs rerun-sdk[catalog] (datafusion is not installed): "
            "pip install 'rerun-sdk[catalog]' or the project's test extra, pip install -e '.[test]'"
        ) from None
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
