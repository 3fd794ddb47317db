"""One definition of each law (issue 11 section 2): the normalizers, the dead zone and the
compensator output are written once, and every fast path runs that code."""

from __future__ import annotations

import hashlib
import io
import math
import re
import subprocess
import sys
import tokenize
from pathlib import Path

import numpy as np
import pytest

import swarmsim
from swarmsim.control import laws
from swarmsim.control.controller import RouteControllers
from swarmsim.theory.compensator import DelayCompensator, compensator_output

PACKAGE = Path(swarmsim.__file__).parent

#: Code that defines a normalizer, the dead zone or the compensator's weights per lag.
LAW_PATTERNS = {
    "atan": re.compile(r"\b(math\.atan|np\.arctan|numpy\.arctan|_TAN_3PI_8)\b"),
    "tanh": re.compile(r"\b(math\.tanh|np\.tanh|numpy\.tanh)\b"),
    "saturation": re.compile(
        r"theta\s*/\s*[\w.]*theta_max|min\(\s*1\.0\s*,\s*max\(\s*-1\.0|clip\([^)]*-1\.0\s*,\s*1\.0"
    ),
    "dead zone": re.compile(r"abs\([^()]*\)\s*<\s*[\w.\[\]]*delta"),
    "compensator weights": re.compile(r"\bC_blocks\b"),
}
#: Where each may appear.
HOME = {
    "atan": {"control/laws.py"},
    "tanh": {"control/laws.py"},
    "saturation": {"control/laws.py"},
    "dead zone": {"control/laws.py"},
    "compensator weights": {"theory/compensator.py"},
}


def code_only(text: str) -> str:
    """``text`` without its comments and string literals (docstrings may name a law)."""
    toks = tokenize.generate_tokens(io.StringIO(text).readline)
    return tokenize.untokenize(t for t in toks if t.type not in (tokenize.COMMENT, tokenize.STRING))


def law_sites(root: Path) -> dict[str, set[str]]:
    """For each pattern, the files under ``root`` (relative paths) whose code matches it."""
    found: dict[str, set[str]] = {k: set() for k in LAW_PATTERNS}
    for path in root.rglob("*.py"):
        text = code_only(path.read_text())
        for name, pat in LAW_PATTERNS.items():
            if pat.search(text):
                found[name].add(path.relative_to(root).as_posix())
    return found


def test_each_law_is_defined_once_in_the_package():
    found = law_sites(PACKAGE)
    for name, files in found.items():
        assert files == HOME[name], (name, files)


def test_the_scan_finds_a_second_definition(tmp_path):
    """The check above is not vacuous: a copy of a law elsewhere is reported."""
    (tmp_path / "control").mkdir()
    (tmp_path / "control" / "laws.py").write_text((PACKAGE / "control" / "laws.py").read_text())
    (tmp_path / "kernel.py").write_text(
        "def f(y, delta, theta):\n"
        "    if abs(y) < delta:\n"
        "        return 0.0\n"
        "    return 2 / math.pi * math.atan(theta) + np.tanh(theta)\n"
    )
    found = law_sites(tmp_path)
    for name in ("atan", "tanh", "dead zone"):
        assert found[name] == {"control/laws.py", "kernel.py"}, name


# ---------------------------------------------------------------- the definitions
def test_atan_within_two_ulp_and_odd():
    x = np.concatenate(
        [
            np.geomspace(1e-300, 1e300, 4001),
            np.linspace(0.0, 3.0, 3001),
            [0.66, math.nextafter(0.66, 1.0), 2.41421356237309504880, math.inf],
        ]
    )
    for v in x:
        got = laws.atan(float(v))
        assert abs(got - math.atan(v)) <= 2 * math.ulp(math.atan(v)), v
        assert laws.atan(-float(v)) == -got
    assert math.isnan(laws.atan(math.nan))


@pytest.mark.parametrize("name", laws.NORMALIZERS)
def test_compiled_paths_run_the_plain_definition_bit_for_bit(name):
    """The numba ufunc (the NumPy paths; the kernel compiles the same code) and the plain
    Python law (the vehicle level) give the same bits, dead-zone edges included."""
    from swarmsim.control.jit import guidance_ufunc, normalize_ufunc

    rng = np.random.default_rng(11)
    kind = laws.normalizer_code(name, 2.0)
    y = np.concatenate([rng.normal(0.0, 5.0, 400), [0.0, -0.0, 1.25, -1.25, 1e300, -1e300]])
    gain = rng.uniform(0.05, 3.0, y.size)
    delta = np.where(rng.random(y.size) < 0.5, 0.0, rng.uniform(0.0, 3.0, y.size))
    delta[-4:-2] = 1.25  # exactly on the edge: outside the zone
    plain = np.array(
        [laws.guidance(a, g, d, kind, 2.0) for a, g, d in zip(y, gain, delta, strict=True)]
    )
    np.testing.assert_array_equal(guidance_ufunc()(y, gain, delta, kind, 2.0), plain)
    assert np.count_nonzero(plain == 0.0) > 10 and np.all(plain[-4:-2] != 0.0)
    theta = y * gain
    np.testing.assert_array_equal(
        normalize_ufunc()(kind, theta, 2.0), [laws.normalize(kind, v, 2.0) for v in theta]
    )


def test_the_vehicle_level_runs_the_plain_law_without_numba():
    """A vehicle-level process never loads numba (about 50 MB and a fraction of a second)."""
    code = (
        "import sys; from swarmsim.scenario.loader import load_scenario; "
        "from swarmsim.vehicles import simulate_vehicles; "
        "simulate_vehicles(load_scenario('paper/case-2-3'), replicates=1, seed=1, steps=20); "
        "print('numba' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_route_controllers_apply_the_law():
    ctl = RouteControllers("tanh", gain=[0.5, 2.0], delta=[0.0, 1.0])
    y = np.array([[3.0, 0.9], [-3.0, -1.0]])
    want = [[math.tanh(1.5), 0.0], [-math.tanh(1.5), -math.tanh(2.0)]]
    np.testing.assert_allclose(ctl.guidance(y), want, rtol=0, atol=1e-15)


@pytest.mark.parametrize(("h", "d"), [(0.1, 1), (0.2, 4)])
def test_compensator_output_on_floats_and_arrays_agree(h, d):
    """The one compensator definition, run on floats (vehicle level) and on arrays over PPs
    and replicates (NumPy reference), from a ring that has wrapped around."""
    comp = DelayCompensator(h, d)
    coef = comp.lag_coefficients
    rng = np.random.default_rng(d)
    t = 3 * d + 2
    hist = rng.integers(-2, 3, size=(2, d, 5)).astype(float)  # (in/out, ring, replicates)
    x = rng.normal(10.0, 3.0, size=(2, 5))
    arr = compensator_output(coef, x[0], x[1], hist[0], hist[1], t, d)
    for r in range(5):
        one = compensator_output(
            coef, float(x[0, r]), float(x[1, r]), list(hist[0, :, r]), list(hist[1, :, r]), t, d
        )
        assert one == (arr[0][r], arr[1][r])
    # and it is (41-a): u(t - lag) sits at ring position (t - lag) % d
    u_hist = np.stack([hist[:, (t - d + j) % d, 0] for j in range(d)])  # u(t-d) .. u(t-1)
    np.testing.assert_allclose(
        comp.C_bar @ np.concatenate([x[:, 0], u_hist.ravel()]),
        [arr[0][0], arr[1][0]],
        rtol=0,
        atol=1e-12,
    )


def test_kernel_cache_is_keyed_on_the_laws_source():
    """numba notices edits of the cached function's own file only; the step loop carries a
    digest of the files that define its laws, so an edited law is recompiled."""
    from swarmsim.aggregate import kernel
    from swarmsim.control import jit
    from swarmsim.theory import compensator

    want = hashlib.sha256(
        (PACKAGE / "control" / "laws.py").read_bytes()
        + Path(compensator.__file__).read_bytes()
        + (PACKAGE / "control" / "actuator.py").read_bytes()  # the swarm actuator's draw
    ).hexdigest()
    assert want == jit.LAWS_DIGEST
    cells = [c.cell_contents for c in kernel.run_block.py_func.__closure__]
    assert want in cells
