"""Shared fixtures: the paper's factory and a small fork-join factory."""

from __future__ import annotations

import pytest

from swarmsim.factory import Factory, cycle, star

#: The paper's Section V: six PPs on a cycle, h = 0.1, initial levels of Table 1.
PAPER_H = 0.1
PAPER_INPUT = [15.0, 40.0, 30.0, 10.0, 5.0, 2.0]
PAPER_OUTPUT = [27.0, 25.0, 2.0, 15.0, 30.0, 17.0]


@pytest.fixture
def paper_cycle() -> Factory:
    """The paper's cyclic factory (N = 6, h = 0.1), no route delays."""
    return Factory.from_graph(
        cycle(6), h=PAPER_H, input_levels=PAPER_INPUT, output_levels=PAPER_OUTPUT
    )


@pytest.fixture
def star4() -> Factory:
    """Fork-join with four PPs: 1 -> 2, 1 -> 3, 2 -> 4, 3 -> 4 (routes share buffers)."""
    return Factory.from_graph(star(4), h=PAPER_H, input_levels=0.0, output_levels=0.0)


@pytest.fixture
def strict_rerun():
    """rerun's strict mode for one test: bad data raises instead of being dropped with a warning."""
    import rerun as rr

    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(False)
