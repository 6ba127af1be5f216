"""From Modelica to FMUs: the front end, causalisation, C code generation, the modelDescription,
the build (the C ``runtime/`` inside every FMU), controller FMUs, and the SSP and FMI
cross-check writers.
"""

__all__ = ["INTEGRATORS"]

#: doStep's integrators a build may link (``build --integrator``): here, not in ``build``, so that
#: the command line lists them without importing CasADi
INTEGRATORS = ("limex", "limex-dense", "cvode")
