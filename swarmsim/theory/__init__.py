"""Dissipativity theory of the paper: local indices, the delay compensator (Prop. 8),
the network condition (Prop. 5 / 47), design procedures and the exact drift."""

from swarmsim.theory.compensator import CompensatorCertificate, DelayCompensator, gamma_m_delay
from swarmsim.theory.design import Design, design
from swarmsim.theory.local import gamma_m_no_delay, local_certificate
from swarmsim.theory.network import NetworkCondition, network_condition

__all__ = [
    "CompensatorCertificate",
    "DelayCompensator",
    "Design",
    "NetworkCondition",
    "design",
    "gamma_m_delay",
    "gamma_m_no_delay",
    "local_certificate",
    "network_condition",
]
