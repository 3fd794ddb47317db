"""The aggregate stochastic model of the paper (eqs. 3, 8, 12, 34), vectorized over replicates."""

from swarmsim.aggregate.model import (
    AggregateResult,
    StreamedRun,
    levels_frame,
    simulate_aggregate,
    stream_aggregate,
)

__all__ = [
    "AggregateResult",
    "StreamedRun",
    "levels_frame",
    "simulate_aggregate",
    "stream_aggregate",
]
