"""scenarios/topologies/: general factories designed with delta = "min" (Procedures 1 and 2).

What the files promise in their comments is checked here from the design, not restated: the
design sits on (47) with routes sharing buffers where the file says so, Procedure 2 variants use
the true inbound delays, and the gains differ from PP to PP.
"""

from __future__ import annotations

import numpy as np
import pytest

from swarmsim.scenario import load_scenario
from swarmsim.scenario.builtin import builtin_names
from swarmsim.theory import design

TOPOLOGIES = [n for n in builtin_names() if n.startswith("topologies/")]
#: Families whose routes share buffers (B^T B not diagonal); a line, like a cycle, has none.
SHARED = ("assembly-tree", "distribution-tree", "grid", "random-mesh")


def test_every_family_has_both_procedures() -> None:
    families = {n.removeprefix("topologies/").rsplit("-", 1)[0] for n in TOPOLOGIES}
    assert families == {"line", *SHARED}
    for fam in families:
        for proc in ("procedure1", "procedure2"):
            assert f"topologies/{fam}-{proc}" in TOPOLOGIES


@pytest.mark.parametrize("name", TOPOLOGIES)
def test_designed_on_the_boundary_of_47(name: str) -> None:
    sc = load_scenario(name)
    d = design(sc.factory, sc.control, sc.factory.route_delays)
    assert d.network.holds
    assert abs(d.network.margin) < 1e-9
    assert len(set(np.round(sc.factory.h, 12))) > 1, "gains should differ between PPs"
    btb = (sc.factory.B.T @ sc.factory.B).toarray()
    shares = bool(np.any(btb - np.diag(np.diag(btb))))
    assert shares == name.removeprefix("topologies/").startswith(SHARED)
    if shares:
        # The cyclic formula 2 max gamma_m would not be enough here.
        assert d.network.cyclic_formula < d.network.delta_min - 1e-9
    if name.endswith("procedure2"):
        assert d.delay_mismatches() == []
        assert sc.factory.route_delays.max() > 0
    else:
        assert sc.factory.route_delays.max() == 0


@pytest.mark.slow
@pytest.mark.parametrize("name", TOPOLOGIES)
def test_swarmsim_check_certifies_every_topology(name: str, capsys) -> None:
    # The whole check, Monte Carlo included, at its default false-alarm rate.
    from swarmsim.cli.main import main

    assert main(["check", name]) == 0, capsys.readouterr().out
