"""The physical floor's buffers and event count use SimPy's public API only (issue 11 s. 2)."""

from __future__ import annotations

import dataclasses
import io
import math
import re
import tokenize
from pathlib import Path

import pytest
import simpy

import swarmsim
from swarmsim.vehicles import simulate_vehicles
from swarmsim.vehicles.buffer import Buffer

PACKAGE = Path(swarmsim.__file__).parent

#: SimPy's private attributes that swarmsim once used or could be tempted by.
SIMPY_PRIVATE = re.compile(
    r"\.(_level|_capacity|_trigger_put|_trigger_get|_do_put|_do_get|_eid|_queue|_now"
    r"|_active_proc|_ok|_defused|_value|_target|_generator)\b"
)


def private_uses(root: Path) -> list[str]:
    """``file:line`` of every use of a SimPy private attribute in code (not in text) below
    ``root``."""
    hits = []
    for path in sorted(root.rglob("*.py")):
        toks = tokenize.generate_tokens(io.StringIO(path.read_text()).readline)
        code = tokenize.untokenize(
            t for t in toks if t.type not in (tokenize.COMMENT, tokenize.STRING)
        )
        for no, line in enumerate(code.splitlines(), 1):
            if SIMPY_PRIVATE.search(line):
                hits.append(f"{path.relative_to(root)}:{no}")
    return hits


def test_no_simpy_private_attributes_in_the_package():
    assert private_uses(PACKAGE) == []


def test_the_scan_finds_private_attributes(tmp_path):
    (tmp_path / "floor.py").write_text(
        "# env._eid in a comment is fine\n"
        "def count(env):\n"
        "    return next(env._eid) - len(env._queue)\n"
        "def fill(c):\n"
        "    c._level += 1\n"
    )
    assert private_uses(tmp_path) == ["floor.py:3", "floor.py:5"]


# ---------------------------------------------------------------- the buffer
def test_blocked_drops_are_served_first_come_first_served():
    env = simpy.Environment()
    buf = Buffer(env, capacity=3.0, init=3.0)
    served = []

    def vehicle(name: str, delay: float):
        yield env.timeout(delay)
        yield buf.put(1.0)
        served.append((name, env.now))

    def production():
        for t in (5, 6, 7):
            yield env.timeout(t - env.now)
            buf.take_now(0.5)  # room 0.5: nobody fits yet
            yield env.timeout(0.25)
            buf.take_now(0.5)  # room 1.0: the first in line drops

    for name, delay in (("a", 1.0), ("b", 2.0), ("c", 3.0)):
        env.process(vehicle(name, delay))
    env.process(production())
    env.run()
    assert served == [("a", 5.25), ("b", 6.25), ("c", 7.25)]
    assert buf.level == 3.0 and not buf.put_queue


def test_room_is_zero_while_someone_waits_and_put_fits_at_once_otherwise():
    env = simpy.Environment()
    buf = Buffer(env, capacity=2.0, init=1.5)
    assert buf.room() == 0.5
    ev = buf.put(0.5)
    assert ev.triggered and buf.level == 2.0  # fitted: no wait
    blocked = buf.put(1.0)
    assert not blocked.triggered and buf.room() == 0.0
    buf.take_now(1.5)  # level 0.5: the blocked unit goes in
    assert blocked.triggered and buf.level == 1.5 and buf.room() == 0.5
    buf.add_now(0.5)
    assert buf.level == 2.0


@pytest.mark.parametrize(
    ("capacity", "init", "what"),
    [(0.0, 0.0, "capacity"), (-1.0, 0.0, "capacity"), (2.0, 3.0, "level"), (2.0, -1.0, "level")],
)
def test_buffer_rejects_bad_sizes(capacity, init, what):
    with pytest.raises(ValueError, match=what):
        Buffer(simpy.Environment(), capacity=capacity, init=init)


def test_unbounded_buffer():
    buf = Buffer(simpy.Environment(), capacity=math.inf, init=10.0)
    assert buf.room() == math.inf


# ---------------------------------------------------------------- the event count
def test_des_events_counts_every_processed_event(monkeypatch):
    """The floor's own count equals an independent one (a counting Environment.step)."""
    from swarmsim.scenario.loader import load_scenario
    from swarmsim.vehicles import floor as floor_mod

    counted = []

    class Counting(simpy.Environment):
        def __init__(self) -> None:
            super().__init__()
            self.n = 0
            counted.append(self)

        def step(self) -> None:
            self.n += 1
            super().step()

    monkeypatch.setattr(floor_mod.simpy, "Environment", Counting)
    sc = load_scenario("paper/case-2-3")
    for mode in ("physical", "aggregate"):
        counted.clear()
        table = {"mode": mode, "fleet": 30} if mode == "physical" else {"mode": mode}
        res = simulate_vehicles(
            dataclasses.replace(sc, vehicles=table), replicates=1, seed=2, steps=40
        )
        assert len(counted) == 1
        assert res.summary()["des_events"] == counted[0].n > 40
