"""Design procedures: from a factory and a control spec to route controllers with their
stability certificate (Procedure 1, Procedure 2, or the paper's consensus algorithm)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmsim.control.controller import LAWS, RouteControllers
from swarmsim.control.spec import ControlSpec
from swarmsim.errors import DesignError
from swarmsim.factory.factory import Factory
from swarmsim.theory.compensator import DelayCompensator
from swarmsim.theory.local import gamma_m_no_delay, local_certificate
from swarmsim.theory.network import MARGIN_TOL, NetworkCondition, network_condition
from swarmsim.theory.swarm import swarm_dead_zone

__all__ = ["Design", "design", "inbound_delays"]


def inbound_delays(factory: Factory, route_delays: np.ndarray) -> list[int | None]:
    """Per PP, the common delay of its inbound routes, or None when they differ.

    A PP with no inbound route (the head of a line or a star) receives nothing late, so
    its delay is 0 (no compensator), not "different".
    """
    out: list[int | None] = []
    for i in range(factory.n_pp):
        ds = set(route_delays[factory.route_dest == i].tolist())
        out.append(0 if not ds else int(ds.pop()) if len(ds) == 1 else None)
    return out


@dataclass(frozen=True, eq=False)
class Design:
    """A resolved controller design and its certificate.

    Attributes
    ----------
    law:
        The control law.
    gamma_m:
        ``(N,)`` local dissipativity index of each PP: ``1 / (2 (1 - h))`` without a
        compensator, (44) with one.
    nominal_delay:
        ``(N,)`` compensator delay per PP in steps (0 = no compensator).
    compensators:
        Per PP, the :class:`DelayCompensator` or None.
    controllers:
        The route controllers (gains, the dead zones they apply, normalizer).
    network:
        The network condition (47) at the design's ``delta``.
    route_delays:
        ``(M,)`` transport delays in steps the design was made for (reported as
        ``delays``); None falls back to the factory's ``route_delays``.
    osp_index:
        ``(M,)`` OSP index ``delta`` of each route cascade, the one (47) requires (units of
        material); None: the controllers' dead zones (the single actuator's design).
    vehicles:
        K candidate vehicles per route of the swarm actuator (1: the actuator (8)).
    min_dead_zone:
        ``(M,)`` smallest dead zone that makes each route OSP with index ``osp_index`` under
        the actuator (:func:`~swarmsim.theory.swarm.swarm_dead_zone`); None: ``delta``.
    """

    law: str
    factory: Factory
    gamma_m: np.ndarray
    nominal_delay: np.ndarray
    compensators: tuple[DelayCompensator | None, ...]
    controllers: RouteControllers
    network: NetworkCondition
    route_delays: np.ndarray | None = None
    osp_index: np.ndarray | None = None
    vehicles: int = 1
    min_dead_zone: np.ndarray | None = None

    @property
    def delta(self) -> np.ndarray:
        """``(M,)`` OSP index ``delta`` of each route (the one (47) requires), units of material."""
        return self.controllers.delta if self.osp_index is None else self.osp_index

    @property
    def dead_zone(self) -> np.ndarray:
        """``(M,)`` dead zones the controllers apply, units of material (``delta`` for K = 1
        unless ``[control] dead_zone`` overrides it)."""
        return self.controllers.delta

    @property
    def dead_zone_admissible(self) -> np.ndarray:
        """``(M,)`` True where the applied dead zone is at least the smallest one the route's
        OSP index needs under the actuator (docs/theory.md, 9)."""
        need = self.delta if self.min_dead_zone is None else self.min_dead_zone
        return self.dead_zone >= need

    @property
    def delta_min(self) -> float:
        return self.network.delta_min

    @property
    def margin(self) -> float:
        return self.network.margin

    @property
    def osp(self) -> bool:
        """True when every route cascade is output strictly passive (delta > 0)."""
        return bool((self.delta > 0).all())

    @property
    def verdict(self) -> str:
        """``stable`` when (47) holds with OSP routes; ``passive only`` for consensus; else
        ``violated`` (also when a route's dead zone is narrower than its OSP index ``delta``
        needs under the actuator: that route is not OSP with index ``delta``).

        This judges the design's own model: the plant with the delays the design assumes
        (:meth:`delay_mismatches` lists the PPs where the plant's delays differ from them).
        """
        if not self.osp:
            return "passive only"
        ok = self.network.holds and bool(self.dead_zone_admissible.all())
        return "stable" if ok else "violated"

    @property
    def margin_tolerance(self) -> float:
        """Rounding tolerance of the margin of (47), units of material: the eigen-solver's
        tolerance scaled by the size of the matrix's entries."""
        scale = 1.0 + float(self.delta.max(initial=0.0)) + 4.0 * float(self.gamma_m.max())
        return MARGIN_TOL * scale

    @property
    def on_boundary(self) -> bool:
        """True when (47) holds with margin 0 to rounding (``delta = "min"``, or a ``delta`` set
        to ``delta_min``): stable by Prop. 5, with nothing to spare."""
        return self.osp and self.network.holds and abs(self.margin) <= self.margin_tolerance

    def delay_mismatches(self) -> list[str]:
        """PPs whose inbound routes have plant delays (``route_delays``) other than the one
        the design assumes for them: its nominal delay ``d_n`` (0 without a compensator, so
        every delayed PP under ``consensus`` or ``procedure1``). A PP with no inbound route
        matches. Where this is not empty, the local indices and (47) describe another
        plant than the one simulated, and the verdict does not certify it."""
        f = self.factory
        delays = np.asarray(f.route_delays if self.route_delays is None else self.route_delays)
        out = []
        for i in range(f.n_pp):
            true = sorted(set(delays[f.route_dest == i].tolist()))
            d_n = int(self.nominal_delay[i])
            if true and true != [d_n]:
                shown = true[0] if len(true) == 1 else true
                out.append(f"PP {f.pp_label(i)}: designed for delay {d_n}, plant {shown}")
        return out

    def certificates(self) -> list[dict]:
        """Per-PP local certificates (Procedure 1 KYP or Proposition 8)."""
        certs = []
        for i, comp in enumerate(self.compensators):
            c = (
                comp.certificate().to_dict()
                if comp is not None
                else local_certificate(self.factory.h[i]).__dict__
            )
            certs.append({"pp": self.factory.pp_ids[i], **c})
        return certs

    def to_dict(self) -> dict:
        """JSON-ready design block (PP ids and routes as users see them)."""
        f = self.factory
        return {
            "law": self.law,
            "normalizer": self.controllers.normalizer,
            "gain": self.controllers.gain.tolist(),
            "gamma_m": self.gamma_m.tolist(),
            "nominal_delay": self.nominal_delay.tolist(),
            "actuator": "single" if self.vehicles == 1 else "swarm",
            "vehicles": self.vehicles,
            "delta": self.delta.tolist(),
            "dead_zone": self.dead_zone.tolist(),
            "min_dead_zone": (
                self.delta if self.min_dead_zone is None else self.min_dead_zone
            ).tolist(),
            "delta_min": self.delta_min,
            "cyclic_formula": self.network.cyclic_formula,
            "margin": self.margin,
            "verdict": self.verdict,
            # (47) holds with margin 0 to rounding: say so, not "stable (margin +0.0000)".
            "on_boundary": self.on_boundary,
            "delay_mismatch": self.delay_mismatches(),
            "routes": f.route_labels(),
            # The delays passed to design() (the plant's), not the graph's nominal ones.
            "delays": np.asarray(
                f.route_delays if self.route_delays is None else self.route_delays
            ).tolist(),
        }


def _per(key: str, value, size: int, what: str) -> np.ndarray:
    """``value`` (a number or ``size`` numbers) as a float array, or a DesignError naming it."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    if arr.shape != (size,):
        raise DesignError(f"{key} = {value!r}: give a number or a list of {size} values ({what})")
    return arr


def design(
    factory: Factory,
    spec: ControlSpec,
    route_delays: np.ndarray | None = None,
    vehicles: int = 1,
) -> Design:
    """Run the design procedure named by ``spec.law`` on ``factory``.

    ``route_delays`` (steps, per route) are the delays the plant really has, used to pick
    the compensator's nominal delay when ``spec.nominal_delay`` is None; they default to
    the factory's ``route_delays``. ``vehicles`` is the swarm actuator's K per route (1: the
    actuator (8)): ``delta`` stays the OSP index (47) requires, and the controllers apply the
    dead zone that index needs under the actuator (:func:`swarm_dead_zone`), or
    ``spec.dead_zone`` where it is given.
    """
    if spec.law not in LAWS:
        raise DesignError(f"law = {spec.law!r}: allowed are {', '.join(LAWS)}")
    n, m = factory.n_pp, factory.n_routes
    delays = factory.route_delays if route_delays is None else np.asarray(route_delays)
    if delays.shape != (m,):
        raise DesignError(f"route delays = {delays.tolist()!r}: need {m} values (one per route)")
    d_n = np.zeros(n, dtype=np.int64)
    if spec.law == "procedure2":
        if spec.nominal_delay is None:
            inbound = inbound_delays(factory, delays)
            if any(d is None for d in inbound):
                i = inbound.index(None)
                raise DesignError(
                    f"PP {factory.pp_label(i)}: inbound routes have different delays; give "
                    "control.nominal_delay explicitly"
                )
            d_n[:] = inbound
        else:
            # Checked as floats first: an int cast would silently turn 2.5 into 2.
            raw = _per("control.nominal_delay", spec.nominal_delay, n, "one per PP")
            if not np.all(np.isfinite(raw) & (raw == np.round(raw))):
                raise DesignError(
                    f"control.nominal_delay = {spec.nominal_delay!r}: delays are whole steps"
                )
            d_n[:] = raw.astype(np.int64)
        if (d_n < 0).any():
            raise DesignError(f"nominal_delay must be >= 0 steps, got {d_n.tolist()}")
    comps = tuple(
        DelayCompensator(float(factory.h[i]), int(d_n[i])) if d_n[i] >= 1 else None
        for i in range(n)
    )
    gamma = np.array(
        [
            c.gamma_m if c is not None else gamma_m_no_delay(factory.h[i])
            for i, c in enumerate(comps)
        ]
    )
    base = network_condition(factory.B, gamma)
    if spec.law == "consensus":
        delta = np.zeros(m)
    elif isinstance(spec.delta, str):
        if spec.delta != "min":
            raise DesignError(f"delta = {spec.delta!r}: allowed are 'min' or a number >= 0")
        delta = np.full(m, base.delta_min)
    else:
        delta = _per("control.delta", spec.delta, m, "one per route")
        if not np.all(np.isfinite(delta) & (delta >= 0)):
            raise DesignError(f"control.delta = {spec.delta!r}: must be 'min' or numbers >= 0")
    gain = _per("control.gain", spec.gain, m, "one per route")
    if isinstance(vehicles, bool) or int(vehicles) != vehicles or vehicles < 1:
        raise DesignError(f"vehicles = {vehicles!r}: the swarm actuator needs an integer K >= 1")
    vehicles = int(vehicles)
    try:
        # The derived dead zone needs the normalizer without its dead zone: checked first.
        bare = RouteControllers(spec.normalizer, gain, np.zeros(m), spec.theta_max)
        need = swarm_dead_zone(delta, vehicles, bare.f, gain) if vehicles > 1 else delta.copy()
        if spec.dead_zone is None:
            applied = need
        else:
            applied = _per("control.dead_zone", spec.dead_zone, m, "one per route")
        controllers = RouteControllers(spec.normalizer, gain, applied, spec.theta_max)
    except ValueError as exc:  # bad gain, normalizer or theta_max: one error type for callers
        raise DesignError(f"control: {exc}") from exc
    # base was evaluated at delta_min already: reuse it for delta = "min" (one eigen-solve less)
    at_min = spec.law != "consensus" and isinstance(spec.delta, str)
    net = base if at_min else network_condition(factory.B, gamma, delta)
    return Design(
        spec.law,
        factory,
        gamma,
        d_n,
        comps,
        controllers,
        net,
        np.asarray(delays),
        osp_index=delta,
        vehicles=vehicles,
        min_dead_zone=need,
    )
