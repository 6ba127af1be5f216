"""The runtime's dense LU (harness/runtime/linalg.c), compiled alone, against numpy.

The LU row-interchange bug of commit bf1f5e5 (swaps applied interleaved with the forward
sweep while the factorisation swapped whole rows) lived in the runtime until the finger's
stiff contact exposed it. These tests use matrices that pivot at later steps, and show that
the interleaved solve would fail on them.
"""
from __future__ import annotations

import ctypes
import subprocess

import numpy as np
import pytest

from harness.toolchain.build import RUNTIME, find_compiler


@pytest.fixture(scope="module")
def linalg(tmp_path_factory):
    out = tmp_path_factory.mktemp("linalg") / "liblinalg.so"
    subprocess.run([find_compiler(), "-shared", "-fPIC", "-O2", "-std=c99", str(RUNTIME / "linalg.c"),
                    "-o", str(out), "-lm"], check=True)
    lib = ctypes.CDLL(str(out))
    dp, ip = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
    lib.bench_lu_factor.argtypes = [dp, ip, ctypes.c_int]
    lib.bench_lu_factor.restype = ctypes.c_int
    lib.bench_lu_solve.argtypes = [dp, ip, ctypes.c_int, dp]
    lib.bench_lu_solve.restype = None
    return lib


def factor(lib, A):
    """C's factors of A: (column-major LU as a numpy matrix, pivots, status)."""
    n = A.shape[0]
    F = np.asfortranarray(A, dtype=float).copy(order="F")
    piv = np.zeros(n, dtype=np.intc)
    st = lib.bench_lu_factor(F.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
                             piv.ctypes.data_as(ctypes.POINTER(ctypes.c_int)), n)
    return F, piv, st


def solve(lib, F, piv, b):
    x = np.array(b, dtype=float)
    lib.bench_lu_solve(F.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
                       piv.ctypes.data_as(ctypes.POINTER(ctypes.c_int)), F.shape[0],
                       x.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
    return x


def interleaved_solve(F, piv, b):
    """The solve of bf1f5e5: each swap applied just before its column of the forward sweep."""
    n = len(b)
    x = np.array(b, dtype=float)
    for k in range(n):
        if piv[k] != k:
            x[[k, piv[k]]] = x[[piv[k], k]]
        x[k + 1:] -= F[k + 1:, k] * x[k]
    for k in range(n - 1, -1, -1):
        x[k] /= F[k, k]
        x[:k] -= F[:k, k] * x[k]
    return x


def matrices(rng, count=300):
    """Random matrices of sizes 1-12, half of them with a small leading diagonal so that
    later pivots move rows, kept when reasonably conditioned."""
    out = []
    while len(out) < count:
        n = int(rng.integers(1, 13))
        A = rng.normal(size=(n, n))
        if len(out) % 2:
            A[np.diag_indices(n)] *= 1e-3              # pivoting at (almost) every step
        if np.linalg.cond(A) < 1e8:
            out.append(A)
    return out


def test_factors_reconstruct_the_permuted_matrix(linalg):
    rng = np.random.default_rng(1)
    for A in matrices(rng, 100):
        F, piv, st = factor(linalg, A)
        assert st == 0
        n = A.shape[0]
        L = np.tril(F, -1) + np.eye(n)
        U = np.triu(F)
        PA = A.copy()
        for k in range(n):                          # the swaps in the order they were made
            PA[[k, piv[k]]] = PA[[piv[k], k]]
        assert np.allclose(L @ U, PA, rtol=0, atol=1e-12 * np.abs(A).max() * n)
        assert np.all(np.abs(L) <= 1 + 1e-15)       # partial pivoting bounds the multipliers


def test_solve_matches_numpy_and_the_bug_would_not(linalg):
    rng = np.random.default_rng(2)
    later_pivots = wrong_if_interleaved = 0
    for A in matrices(rng):
        b = rng.normal(size=A.shape[0])
        F, piv, st = factor(linalg, A)
        assert st == 0
        x = solve(linalg, F, piv, b)
        ref = np.linalg.solve(A, b)
        cond = np.linalg.cond(A)
        assert np.linalg.norm(x - ref) <= 1e-13 * cond * max(1.0, np.linalg.norm(ref)), (A, b)
        if any(piv[k] != k for k in range(1, len(piv))):
            later_pivots += 1
            bad = interleaved_solve(F, piv, b)
            if np.linalg.norm(bad - ref) > 1e-6 * max(1.0, np.linalg.norm(ref)):
                wrong_if_interleaved += 1
    assert later_pivots >= 200
    assert wrong_if_interleaved >= 100, "the matrices must be able to expose the interleaved-swap bug"


def test_singular_and_non_finite_matrices_are_refused(linalg):
    assert factor(linalg, np.zeros((3, 3)))[2] == -1
    A = np.eye(3)
    A[2, 2] = 0.0
    assert factor(linalg, A)[2] == -1
    A = np.eye(3)
    A[1, 1] = np.nan
    assert factor(linalg, A)[2] == -1


def test_do_step_refuses_a_communication_point_that_is_not_the_fmus_time(handwriting_fmus):
    """FMI: currentCommunicationPoint continues where the last step ended."""
    from harness.base.errors import FMUError
    from harness.fmi.fmu import FMU

    for version, path in handwriting_fmus.items():
        with FMU(path) as fmu:
            inst = fmu.instantiate("CS")
            try:
                inst.setup()
                inst.do_step(0.0, 1e-3)
                inst.do_step(1e-3 * (1 + 1e-14), 1e-3)          # last-bit differences are accepted
                with pytest.raises(FMUError, match=r"communication point t = 0\.005.*FMU is at t = 0\.002"):
                    inst.do_step(0.005, 1e-3)
            finally:
                inst.free()
