"""Master algorithms: the one table :data:`MASTERS`, name -> :class:`Master`.

A scenario's ``master`` chooses a row (the schema's choices are this table's names);
:func:`harness.sim.cosim.simulate` runs it. A new master is a module here with a ``MASTER``
and its row below.

How a master's run is executed is chosen by the bench, not the scenario: a controller FMU
on a Co-Simulation plant under a master with ``compiled=True`` runs in the C loop
(:mod:`harness.sim.compiled`); a Model Exchange plant is integrated between communication
points (:mod:`harness.sim.model_exchange`); a study's runs of one FMU may go in lockstep
(:mod:`harness.sim.batch`, sample and hold).
"""
from __future__ import annotations

from harness.sim.masters import jacobi, multirate, sample_and_hold
from harness.sim.masters.base import Loop, Master

__all__ = ["MASTERS", "Master", "Loop", "get"]

#: every master algorithm, by the name a scenario's ``master`` gives
MASTERS: dict[str, Master] = {m.name: m for m in (
    sample_and_hold.MASTER,
    jacobi.MASTER,
    multirate.MASTER,
)}


def get(name: str) -> Master:
    """The master ``name``; ``ValueError`` naming the known ones otherwise."""
    if name not in MASTERS:
        raise ValueError(f"unknown master algorithm {name!r} ({' or '.join(MASTERS)})")
    return MASTERS[name]
