"""Independent numpy/scipy models of the paper's plants, used to check the FMUs.

These are written from the geometry (3-D positions, geometric Jacobians, complex-step
derivatives), not from the Modelica equations, so an error in either shows up as a
disagreement.
"""

__all__: list[str] = []
