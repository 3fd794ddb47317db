"""swarmsim: factories whose material is moved by vehicle swarms under probability control.

Layers (dependencies point one way): :mod:`swarmsim.factory` (the graph and its matrices),
:mod:`swarmsim.control` (normalizers, route controllers, the stochastic actuator),
:mod:`swarmsim.theory` (dissipativity design and certificates, exact drift),
:mod:`swarmsim.scenario` (TOML scenarios), :mod:`swarmsim.aggregate` (the paper's aggregate
model), :mod:`swarmsim.vehicles` (the SimPy vehicle level), :mod:`swarmsim.recording` (rerun).
"""

__version__ = "0.1.0"
