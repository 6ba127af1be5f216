"""From Modelica to FMUs: the front end, causalisation, C code generation, the modelDescription,
the build (the C ``runtime/`` inside every FMU), controller FMUs, and the SSP and FMI
cross-check writers.
"""

__all__: list[str] = []
