"""The aggregate stochastic model of the paper (eqs. 3, 8, 12, 34), vectorized over replicates."""

from swarmsim.aggregate.model import AggregateResult, levels_frame, simulate_aggregate

__all__ = ["AggregateResult", "levels_frame", "simulate_aggregate"]
