"""Closed-loop runs: binding a law to an FMU, the run record, the master algorithms
(:mod:`harness.sim.masters`), the compiled loop, lockstep batches and linearisation.
"""

__all__: list[str] = []
