"""Motion in the null space of a Jacobian: share and net drift of the joint path (:func:`nullspace`).
"""
from __future__ import annotations

from dataclasses import replace
from typing import Callable

import numpy as np

from harness.checks.core import CheckResult, _decide, trapezoid

__all__ = ["nullspace"]


def nullspace(t: np.ndarray, q: np.ndarray, qd: np.ndarray, projector: Callable[[np.ndarray], np.ndarray],
              th: dict) -> CheckResult:
    """Null-space invariance (eq 32, Fig 8): the motion leaves the redundant direction almost untouched.

    With N = I − J⁺J(q) the null-space projector and L = ∫‖q̇‖dt the joint path length,
    two criteria, both invariant to the amplitude of the motion and to where the joints'
    zeros are (they read q̇ and N at the configuration, never q itself):

    ``share``  ∫‖N q̇‖dt / L ≤ ``nullspace.share_max``: how much of the path runs along the
               null space;
    ``drift``  ‖∫N q̇ dt‖ / L ≤ ``nullspace.drift_max``: the net displacement of the
               null-space coordinate, relative to the path.

    Fig 8's ‖q‖² and ‖Δq‖², Δq = N q, are reported as the paper draws them (they depend on the
    joint zero and are not judged). A run whose joints move less than ``nullspace.min_path``
    [rad] has nothing to measure the shares on: inconclusive.

    ``projector(q)`` returns the stack of null-space projectors at the samples, shape
    (len(t), n, n), from the Jacobian the system provides.
    """
    N = projector(q)
    vnull = np.einsum("nij,nj->ni", N, qd)
    vn = np.linalg.norm(vnull, axis=1)
    va = np.linalg.norm(qd, axis=1)
    trap = lambda f: trapezoid(t, f)[-1]
    path = float(trap(va))
    drift_vec = trap(vnull)
    dq = np.einsum("nij,nj->ni", N, q)
    nq, ndq = (q ** 2).sum(1), (dq ** 2).sum(1)
    details = {"path_rad": path, "norm_q2_range": float(np.ptp(nq)), "norm_dq2_range": float(np.ptp(ndq))}
    if not path > th["nullspace.min_path"]:
        return CheckResult("nullspace", False, path, th["nullspace.min_path"], inconclusive=True, criterion="path",
                           details=details,
                           message=f"inconclusive: the joints moved {path:.3g} rad in all (below "
                                   f"{th['nullspace.min_path']:g} rad): no motion to measure the null-space share on")
    share = float(trap(vn)) / path
    drift = float(np.linalg.norm(drift_vec)) / path
    lim_s, lim_d = th["nullspace.share_max"], th["nullspace.drift_max"]
    res = _decide("nullspace", [("share", share, lim_s, share <= lim_s), ("drift", drift, lim_d, drift <= lim_d)],
                  message="", details={**details, "share": share, "drift": drift, "drift_threshold": lim_d})
    msg = (f"null-space share of joint motion {share:.3g} (max {lim_s:g}), net null-space drift {drift:.3g} of the "
           f"path (max {lim_d:g}), path {path:.3g} rad")
    return replace(res, message=msg if res.passed else f"{res.criterion} fails: {msg}")
