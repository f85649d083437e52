"""A run's trajectories as one Parquet file (typed columns, the columns of
``trajectories.csv``), self-describing: its schema metadata holds what a replay needs (the
road, the title, the facilitator, the completion time; :meth:`RunRecord.meta
<platoonlc.simulation.record.RunRecord.meta>`). ``benchmark --save-trajectories`` writes
one per run; :class:`~platoonlc.simulation.record.RunRecord` reads them."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from platoonlc.errors import DataError
from platoonlc.fileio import atomic_path

#: the schema metadata key of the replay information
META_KEY = b"platoonlc"
#: the Parquet codec (zstd packs a 25-s run to a few hundred kB)
CODEC = "zstd"


def parquet_bytes(log: pd.DataFrame, meta: dict) -> bytes:
    """``log`` as Parquet, with ``meta`` in the schema metadata."""
    table = pa.Table.from_pandas(log, preserve_index=False)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                           META_KEY: json.dumps(meta).encode()})
    buf = io.BytesIO()
    pq.write_table(table, buf, compression=CODEC)
    return buf.getvalue()


def write_parquet(path: Path, data: bytes) -> None:
    """Write Parquet bytes (:func:`parquet_bytes`) to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def read_parquet(path: Path) -> tuple[pd.DataFrame, dict]:
    """(log, meta) of a run's Parquet file."""
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowInvalid) as exc:
        raise DataError(f"{path}: not a run's trajectory file ({exc})") from None
    raw = (table.schema.metadata or {}).get(META_KEY)
    if raw is None:
        raise DataError(f"{path}: a Parquet file without platoonlc's run information")
    return table.to_pandas(), json.loads(raw)
