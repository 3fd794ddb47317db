"""Many scalar series in one call: one Arrow record batch whose columns name their entities.

A factory of N PPs has 2N buffer series, each its own entity (``/buffers/pp{i}/input`` and
``/output``). One ``send_columns`` (plus one static ``SeriesLines`` log) per entity costs about
half a millisecond of Python each, so on a 200-PP floor the series dominated the recording.
rerun's ``send_record_batch`` takes a single batch whose component columns carry their entity
path in the Arrow field metadata and splits it into one chunk per entity natively: the file
holds the same entities, components and rows as with ``send_columns``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pyarrow as pa
import rerun as rr

__all__ = ["send_scalar_series"]

_NS_PER_S = 1_000_000_000


def _fields(
    entities: Sequence[str], descriptor: rr.ComponentDescriptor, value_type: pa.DataType
) -> list[pa.Field]:
    """A component column per entity, described as rerun itself describes the component."""
    common = {
        b"rerun:kind": b"data",
        b"rerun:archetype": str(descriptor.archetype).encode(),
        b"rerun:component": str(descriptor.component).encode(),
        b"rerun:component_type": str(descriptor.component_type).encode(),
    }
    kind = pa.list_(value_type)
    return [
        pa.field(
            f"{e}:{descriptor.component}",
            kind,
            metadata={**common, b"rerun:entity_path": e.encode()},
        )
        for e in entities
    ]


def send_scalar_series(
    rec: rr.RecordingStream,
    entities: Sequence[str],
    names: Sequence[str],
    values: np.ndarray,
    step: np.ndarray,
    step_seconds: float,
) -> None:
    """Log ``values[:, k]`` as the Scalars series of ``entities[k]``, named ``names[k]``.

    ``values`` is ``(S, K)``; row ``s`` is at ``step[s]`` on the ``step`` timeline and at
    ``step[s] * step_seconds`` seconds on ``sim_time``. The names are logged static
    (``SeriesLines``), as ``rec.log(entity, rr.SeriesLines(names=...), static=True)`` would.
    """
    values = np.asarray(values, dtype=np.float64)
    step = np.asarray(step, dtype=np.int64)
    n_rows, n_series = values.shape
    if len(entities) != n_series or len(names) != n_series or step.shape != (n_rows,):
        raise ValueError(
            f"send_scalar_series: {len(entities)} entities, {len(names)} names, "
            f"values {values.shape}, step {step.shape}: need K entities and names for (S, K) "
            "values and S steps"
        )
    # One value per row: every series shares the offsets 0, 1, ..., S.
    offsets = pa.array(np.arange(n_rows + 1, dtype=np.int32))
    sim_ns = np.rint(step * (step_seconds * _NS_PER_S)).astype(np.int64)
    fields = [pa.field("step", pa.int64()), pa.field("sim_time", pa.duration("ns"))]
    fields += _fields(entities, rr.Scalars.descriptor_scalars(), pa.float64())
    arrays = [pa.array(step), pa.array(sim_ns, type=pa.duration("ns"))]
    arrays += [
        pa.ListArray.from_arrays(offsets, pa.array(c)) for c in np.ascontiguousarray(values.T)
    ]
    rec.send_record_batch(
        pa.RecordBatch.from_arrays(arrays, schema=pa.schema(fields)), index=["step", "sim_time"]
    )
    rec.send_record_batch(
        pa.RecordBatch.from_arrays(
            [pa.array([[str(n)]], type=pa.list_(pa.string())) for n in names],
            schema=pa.schema(_fields(entities, rr.SeriesLines.descriptor_names(), pa.string())),
        ),
        index=None,
    )
