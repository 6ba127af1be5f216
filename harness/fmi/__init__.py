"""FMI: loading an FMU (FMI 2.0 and 3.0, CS and ME) with its archive and modelDescription
checks, units, open-loop simulation and the tolerance-tube comparison of results.
"""

__all__: list[str] = []
