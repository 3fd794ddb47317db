"""The vehicle benchmark's subprocess reports its own peak memory, not its parent's."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

# A parent holding 600 MB more (touched) starts the benchmark's measured subprocess on a tiny
# factory (12 PPs, 24 vehicles, 5 steps) and prints what that subprocess reported.
PARENT = """
import json, numpy as np
from swarmsim.bench.vehicles import _large_subprocess
held = np.ones(600 * 2**20 // 8)
print(json.dumps(_large_subprocess(12, 24, "fleet", 5)))
"""


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="VmHWM is Linux's")
def test_the_large_factory_subprocess_reports_its_own_peak():
    out = subprocess.run([sys.executable, "-c", PARENT], capture_output=True, text=True, check=True)
    run = json.loads(out.stdout.strip().splitlines()[-1])
    assert run["pps"] == 12 and run["trips"] > 0
    # ru_maxrss read the parent's 600 MB and more; the child itself is an interpreter with
    # swarmsim's and SimPy's imports and a tiny floor (about 150 MB measured alone)
    assert run["peak_bytes"] < 400 * 2**20, run["peak_bytes"] / 2**20
