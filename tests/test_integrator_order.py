"""Order of convergence and stiff stability of the runtime's doStep integrator (linearly
implicit Euler, extrapolated over the harmonic sequence 1, 2, 3, 4: order 4), on Modelica
models of Dahlquist's test equation and the Prothero–Robinson problem, against their exact
solutions.

The FMU's tolerance is set so high (1e3) that the error test accepts every step: each
doStep of H ≤ 1e-4 s is then one internal step of size H, and the error is the method's.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from harness.fmi.fmu import FMU
from harness.toolchain.build import build_model

MODELS = Path(__file__).resolve().parent / "data" / "models"
STEPS = (1e-4, 5e-5, 2.5e-5, 1.25e-5)


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("order")
    for name in ("Dahlquist", "ProtheroRobinson"):
        build_model(MODELS / f"{name}.mo", out, fmi_versions=(2,))
    return {name: out / "fmi2" / f"{name}.fmu" for name in ("Dahlquist", "ProtheroRobinson")}


def _final(path: Path, var: str, H: float, T: float, values: dict) -> float:
    with FMU(path) as fmu:
        inst = fmu.instantiate("CS")
        try:
            inst.setup(tolerance=1e3, values=values)
            step = inst.stepper()
            for k in range(int(round(T / H))):
                step(k * H, H)
            return float(inst.get(fmu.vrs([var]))[0])
        finally:
            inst.free()


def _orders(errors) -> np.ndarray:
    e = np.asarray(errors)
    return np.log2(e[:-1] / e[1:])


def test_dahlquist_converges_at_order_four(fmus):
    lam, T = -1000.0, 2e-3
    errors = [abs(_final(fmus["Dahlquist"], "x", H, T, {"lam": lam}) - np.exp(lam * T)) for H in STEPS]
    p = _orders(errors)
    assert np.all((p > 3.6) & (p < 4.4)), (errors, p)


@pytest.mark.parametrize("L", [-1.0, -1000.0])
def test_prothero_robinson_converges_at_order_four_where_not_stiff(fmus, L):
    T = 0.01
    errors = [abs(_final(fmus["ProtheroRobinson"], "y", H, T, {"L": L, "omega": 1000.0}) - np.sin(1000.0 * T))
              for H in STEPS]
    p = _orders(errors)
    assert np.all((p > 3.6) & (p < 4.4)), (errors, p)


def test_prothero_robinson_stiff_follows_the_smooth_solution(fmus):
    """L H from −100 to −12.5: the order drops (the classical order reduction of
    extrapolated linearly implicit Euler on stiff Prothero–Robinson: measured 1.2, 1.7, 2.9),
    but the error shrinks with H and stays small against the unit amplitude."""
    T = 0.01
    errors = [abs(_final(fmus["ProtheroRobinson"], "y", H, T, {"L": -1e6, "omega": 1000.0}) - np.sin(1000.0 * T))
              for H in STEPS]
    assert errors[0] < 1e-5
    assert np.all(_orders(errors) > 1.0), errors


@pytest.mark.parametrize("z", [-1e2, -1e4, -1e6, -1e8])
def test_stiff_decay_of_one_step(fmus, z):
    """One step of Dahlquist's equation with λH = z: |R(z)| < 1 and R(z) → 0 like 1/|z|
    (A-stable on the negative axis, stiffly decaying)."""
    H = 1e-4
    R = _final(fmus["Dahlquist"], "x", H, H, {"lam": z / H})
    assert abs(R) < 1 and abs(R) <= 2.0 / abs(z), R
