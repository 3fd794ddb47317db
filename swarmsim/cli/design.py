"""``swarmsim design``: the design numbers of a scenario (gamma_m, delta, the network margin)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence

from swarmsim.cli.common import add_scenario_argument, design_notes, load
from swarmsim.theory import design

__all__ = ["format_design", "register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "design",
        description="Run the scenario's design procedure and print gamma_m, delta (the OSP index), the dead zone per route, delta_min and the margin of (47).",
    )
    add_scenario_argument(p)
    p.add_argument("--json", action="store_true", help="print the design block as JSON")
    p.set_defaults(func=run)


def format_design(
    block: dict, certificates: list[dict], name: str, notes: Sequence[str] = ()
) -> str:
    """The design block as text for a person, with ``notes`` (see :func:`design_notes`)."""
    lines = [
        f"scenario {name}: law {block['law']}, normalizer {block['normalizer']}, verdict: {block['verdict']}"
        + (", on the boundary of (47)" if block.get("on_boundary") else ""),
        f"  smallest admissible uniform delta (47): {block['delta_min']:.4f}"
        f"   (cyclic formula 2*gamma_m: {block['cyclic_formula']:.4f})",
        f"  margin lambda_min(diag(delta) - B^T Gamma B): {block['margin']:+.6f}"
        + ("  (0 to rounding: on the boundary of (47))" if block.get("on_boundary") else ""),
        _actuator_line(block),
    ]
    lines += [f"  note: {n}" for n in notes]
    lines.append("  PP   gamma_m   d_n   local certificate")
    for i, (g, dn, cert) in enumerate(
        zip(block["gamma_m"], block["nominal_delay"], certificates, strict=True)
    ):
        ok = "holds" if cert.get("holds") else "FAILS"
        lines.append(f"  {i + 1:>2}   {g:.4f}   {dn:>3}   {ok}")
    lines.append("  route        delay   gain     delta   dead zone")
    for (s, d), dl, gn, de, dz, need in zip(
        block["routes"],
        block["delays"],
        block["gain"],
        block["delta"],
        block["dead_zone"],
        block["min_dead_zone"],
        strict=True,
    ):
        flag = "" if dz >= need else f"   < {need:.4f} needed: not OSP with this delta"
        lines.append(f"  {s!s:>3} -> {d!s:<4}  {dl:>5}   {gn:.3f}   {de:.4f}   {dz:.4f}{flag}")
    return "\n".join(lines)


def _actuator_line(block: dict) -> str:
    """What the actuator is and what the dead zone is, for the text output."""
    if block["vehicles"] == 1:
        return "  actuator: single (8); the controllers' dead zone is delta"
    return (
        f"  actuator: swarm of {block['vehicles']} vehicles per route; delta is the OSP index "
        "(47) requires, the dead zone is what the controllers apply (docs/theory.md, 9)"
    )


def run(args: argparse.Namespace) -> int:
    scenario = load(args.scenario)
    dsg = design(
        scenario.factory, scenario.control, scenario.transport.delays, scenario.transport.vehicles
    )
    block = dsg.to_dict()
    certs = dsg.certificates()
    if args.json:
        print(
            json.dumps(
                {"scenario": scenario.name, "design": block, "certificates": certs}, indent=2
            )
        )
    else:
        print(format_design(block, certs, scenario.name, design_notes(scenario, block)))
    return 0
