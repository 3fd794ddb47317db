"""stream_aggregate: the replicates of simulate_aggregate, bit for bit, handed over in batches
of 64 without a whole-run output; errors in a callback end the run; memory stays per batch."""

from __future__ import annotations

import json
import subprocess
import sys
import threading

import numpy as np
import pytest

from swarmsim.aggregate import simulate_aggregate, stream_aggregate
from swarmsim.scenario import load_scenario, parse_scenario, resolve_scenario


def small(delay, law="procedure2", steps=30):
    table = {
        "name": "s",
        "steps": steps,
        "seed": 9,
        "factory": {
            "topology": "cycle",
            "size": 4,
            "production_gain": 0.2,
            "input_levels": [3.0, 11.0, 20.0, 7.0],
            "output_levels": [14.0, 2.0, 9.0, 30.0],
        },
        "control": {"law": law, "normalizer": "arctan", "gain": 0.75},
        "transport": {"delay": delay},
        "disturbances": [{"step": 12, "pp": 2, "buffer": "output", "amount": -4.0}],
    }
    if law == "procedure2":
        table["control"]["nominal_delay"] = 3
    return parse_scenario(table, source="<test>")


def collect(sc, replicates, **kw):
    """Every batch the callback saw, copied: ``{first: (levels, transit)}``, and the run."""
    got: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    lock = threading.Lock()

    def keep(first, levels, transit):
        assert levels.flags.c_contiguous and levels.dtype == np.float64
        assert transit.dtype == np.float64 and transit.shape == levels.shape[:2]
        with lock:
            assert first not in got
            got[first] = (levels.copy(), transit.copy())

    run = stream_aggregate(sc, replicates, on_batch=keep, **kw)
    return got, run


@pytest.mark.parametrize(
    "sc",
    [
        load_scenario(resolve_scenario("paper/case-2-2")),
        load_scenario(resolve_scenario("paper/case-2-3")),
        small({"min": 0, "max": 4, "per": "trip"}),
        small(3, law="procedure1"),
    ],
    ids=["case-2-2", "case-2-3", "trip", "d3"],
)
@pytest.mark.parametrize("threads", [1, 2, 3])
@pytest.mark.parametrize("first", [0, 5, 130])
def test_batches_concatenate_to_simulate_aggregate(sc, threads, first):
    replicates = 150
    got, run = collect(sc, replicates, seed=4, steps=40, first_replicate=first, threads=threads)
    # consecutive ranges of 64 from first_replicate, the last one shorter
    assert sorted(got) == [first, first + 64, first + 128]
    assert [got[k][0].shape[0] for k in sorted(got)] == [64, 64, 22]
    levels = np.concatenate([got[k][0] for k in sorted(got)])
    transit = np.concatenate([got[k][1] for k in sorted(got)])
    whole = simulate_aggregate(sc, replicates, seed=4, steps=40, first_replicate=first)
    np.testing.assert_array_equal(levels, whole.levels)
    np.testing.assert_array_equal(transit, whole.in_transit)
    assert (run.seed, run.steps, run.first_replicate, run.replicates) == (4, 40, first, 150)
    assert run.design.controllers.gain.shape == (sc.factory.n_routes,)
    assert run.wall_s > 0
    assert not np.array_equal(levels[0], levels[1])  # replicates differ


def test_one_replicate_and_defaults():
    sc = small(2, law="procedure1")
    got, run = collect(sc, 1)
    assert list(got) == [0] and got[0][0].shape == (1, sc.steps + 1, 8)
    whole = simulate_aggregate(sc, 1)
    np.testing.assert_array_equal(got[0][0], whole.levels)
    assert run.seed == sc.seed and run.steps == sc.steps


def test_progress_adds_up():
    calls: list[int] = []
    sc = small(3)
    stream_aggregate(sc, 70, on_batch=lambda *a: None, progress=calls.append, threads=2)
    assert sum(calls) == 70 * sc.steps


@pytest.mark.parametrize("threads", [1, 2])
def test_a_failing_callback_ends_the_run_with_its_error(threads):
    calls: list[int] = []

    def fail(first, levels, transit):
        calls.append(first)
        raise RuntimeError(f"callback failed at {first}")

    sc = small(3, steps=200)
    with pytest.raises(RuntimeError, match="callback failed at"):
        stream_aggregate(sc, 64 * 40, on_batch=fail, threads=threads)
    assert 1 <= len(calls) < 40  # the batches not started are dropped


def test_bad_arguments_are_named():
    sc = small(3)
    with pytest.raises(ValueError, match="first_replicate"):
        stream_aggregate(sc, 3, first_replicate=-1, on_batch=lambda *a: None)
    with pytest.raises(ValueError, match="replicates"):
        stream_aggregate(sc, 0, on_batch=lambda *a: None)
    with pytest.raises(ValueError, match="steps"):
        stream_aggregate(sc, 3, steps=0, on_batch=lambda *a: None)
    with pytest.raises(TypeError, match="on_batch"):
        stream_aggregate(sc, 3, on_batch=None)


_PEAK = """
import json, sys
import numpy as np
from swarmsim.aggregate import stream_aggregate
from swarmsim.memory import peak_resident_bytes
from swarmsim.scenario import load_scenario, resolve_scenario
sc = load_scenario(resolve_scenario("paper/case-2-2"))
total = np.zeros(2)
def add(first, levels, transit):
    total[0] += levels[:, -1].sum()  # read the batch (races only on this scratch sum)
stream_aggregate(sc, 64, on_batch=add, threads=2)  # compile/load before the baseline
base = peak_resident_bytes()
stream_aggregate(sc, int(sys.argv[1]), on_batch=add, threads=2)
print(json.dumps({"base": base, "peak": peak_resident_bytes()}))
"""


def _peak_growth(replicates: int) -> int:
    out = subprocess.run(
        [sys.executable, "-c", _PEAK, str(replicates)],
        capture_output=True,
        text=True,
        check=True,
        timeout=600,
    )
    row = json.loads(out.stdout.strip().splitlines()[-1])
    return row["peak"] - row["base"]


@pytest.mark.slow
def test_no_whole_run_output_is_allocated():
    """VmHWM growth of a fresh process streaming R = 10^4 vs R = 10^3 (case 2-2): the full
    output would be 289 MB at R = 10^4 (29 MB at 10^3); streaming stays per batch (2 threads
    x 1.8 MB of levels, plus one generator per replicate of a batch)."""
    full = 10_000 * 301 * 12 * 8
    small_run, large_run = _peak_growth(1_000), _peak_growth(10_000)
    assert large_run - small_run < 0.05 * full, (small_run, large_run)
    assert large_run < 0.1 * full, large_run
