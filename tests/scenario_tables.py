"""Valid scenarios for the tests to start from, as a raw table or as a file's text.

Imported as ``import scenario_tables`` (pytest puts tests/ on sys.path)."""

from __future__ import annotations

from typing import Any


def procedure2_cycle(
    name: str,
    description: str,
    steps: int,
    input_levels: list[float],
    output_levels: list[float],
    delay: int,
    disturbance: tuple[int, int, float],
) -> dict[str, Any]:
    """The paper's kind of scenario as a raw table: a cycle of ``len(input_levels)`` PPs under
    Procedure 2 (arctan, gain 0.75, the dead zone of (47), nominal delay = the transport
    ``delay``), an inflow of 0.05 per step into PP 1, an outflow of 0.05 from the last PP,
    and one output ``disturbance`` ``(step, pp, amount)``."""
    step, pp, amount = disturbance
    return {
        "name": name,
        "description": description,
        "steps": steps,
        "seed": 1,
        "factory": {
            "topology": "cycle",
            "size": len(input_levels),
            "production_gain": 0.1,
            "input_levels": input_levels,
            "output_levels": output_levels,
        },
        "control": {
            "law": "procedure2",
            "normalizer": "arctan",
            "gain": 0.75,
            "delta": "min",
            "nominal_delay": delay,
        },
        "transport": {"delay": delay},
        "flows": [
            {"pp": 1, "buffer": "input", "rate": 0.05},
            {"pp": len(input_levels), "buffer": "output", "rate": -0.05},
        ],
        "disturbances": [{"step": step, "pp": pp, "buffer": "output", "amount": amount}],
    }


def cycle_toml(
    name: str,
    input_levels: list[float],
    output_levels: list[float],
    gain: float,
    delay: int,
    *,
    head: str = "",
    control: str = "",
    transport: str = "",
    tail: str = "",
) -> str:
    """A scenario file's text: a cycle of ``len(input_levels)`` PPs (production gain 0.1)
    under Procedure 1 with ``gain``, 50 steps, transport ``delay``; ``head``, ``control``,
    ``transport``: more lines at the top and in those tables; ``tail``: tables after them."""
    lines = [
        f'name = "{name}"',
        "steps = 50",
        head,
        "[factory]",
        'topology = "cycle"',
        f"size = {len(input_levels)}",
        "production_gain = 0.1",
        f"input_levels = {list(input_levels)}",
        f"output_levels = {list(output_levels)}",
        "[control]",
        'law = "procedure1"',
        f"gain = {gain}",
        control,
        "[transport]",
        f"delay = {delay}",
        transport,
    ]
    return "\n".join(line for line in lines if line) + "\n" + tail
