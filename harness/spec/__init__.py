"""What a run is: the scenario schema, the :class:`~harness.spec.system.System` contract, and
the registry (:mod:`harness.spec.registry`), the one place that finds systems.
"""

__all__: list[str] = []
