"""A user's system for the bench: a 3-joint planar arm reaching a point in the vertical plane.

Written only against the bench's public API (``harness.spec.system``, ``harness.spec.scenario``,
``harness.base.controller``, ``harness.checks``, ``harness.report.verification``): adding it touched nothing
in ``harness/``. A scenario names this folder with ``system = "."``.

Plant ``PlanarReach.mo``: uniform rods (centre of mass at mid-length, inertia m l²/12),
relative joint angles with q1 from +x, gravity g0 along −y, no joint friction.

Law, the natural resolution of redundancy without the pen:
u = g(q) − c q̇ − J_xᵀ k (x − x_d), with k = 50 N/m and c = 0.5 N m s/rad. With
E = ½q̇ᵀHq̇ + ½k|x − x_d|², dE/dt = −c|q̇|², and the loop converges to the 1-D set of
configurations with x = x_d at rest, leaving the redundant direction almost untouched.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np
from pydantic import with_config

from harness import checks as C
from harness.plugin import (
    FORBID,
    Check,
    Controller,
    ControllerFMU,
    DampingWork,
    Parameter,
    Positive,
    ScenarioBase,
    ScenarioError,
    Signal,
    System,
    Vec2,
    Vec3,
    finish_grid,
    pyplot,
)

HERE = Path(__file__).resolve().parent
Q = ("q[1]", "q[2]", "q[3]")
QD = ("qd[1]", "qd[2]", "qd[3]")
U = ("u[1]", "u[2]", "u[3]")
Q0 = (1.2, -0.9, -0.6)


@dataclass(frozen=True)
class Arm3:
    """The arm's nominal model in numpy: kinematics, H(q) from centre-of-mass Jacobians, g(q)."""

    l: tuple[float, float, float] = (0.30, 0.25, 0.15)
    m: tuple[float, float, float] = (1.2, 0.9, 0.4)
    g0: float = 9.81

    def tip(self, q) -> np.ndarray:
        th = np.cumsum(q)
        return np.array([np.dot(self.l, np.cos(th)), np.dot(self.l, np.sin(th))])

    def jacobian(self, q) -> np.ndarray:
        """J_x = ∂(x, y)/∂q, 2 × 3."""
        th = np.cumsum(q)
        lc, ls = np.array(self.l) * np.cos(th), np.array(self.l) * np.sin(th)
        return np.array([-np.cumsum(ls[::-1])[::-1], np.cumsum(lc[::-1])[::-1]])

    def _com_jacobians(self, q):
        th = np.cumsum(q)
        out = []
        for i in range(3):
            J = np.zeros((2, 3))
            for j in range(i + 1):             # joint j moves every point beyond it
                for k in range(j, i + 1):
                    a = self.l[k] * (0.5 if k == i else 1.0)
                    J[0, j] -= a * math.sin(th[k])
                    J[1, j] += a * math.cos(th[k])
            out.append(J)
        return out

    def inertia(self, q) -> np.ndarray:
        """H(q) = Σ m_i J_ciᵀJ_ci + I_i j_iᵀj_i, j_i = (1, …, 1, 0, …) the angular rate of link i."""
        H = np.zeros((3, 3))
        for i, J in enumerate(self._com_jacobians(q)):
            jw = np.array([1.0 if j <= i else 0.0 for j in range(3)])
            H += self.m[i] * J.T @ J + self.m[i] * self.l[i] ** 2 / 12 * np.outer(jw, jw)
        return H

    def potential(self, q) -> float:
        """P(q) = Σ m_i g0 y_ci, the centres of mass at mid-length."""
        th = np.cumsum(q)
        y = np.cumsum(np.array(self.l) * np.sin(th)) - 0.5 * np.array(self.l) * np.sin(th)
        return float(self.g0 * np.dot(self.m, y))

    def gravity(self, q) -> np.ndarray:
        """g(q) = ∂P/∂q, P = Σ m_i g0 y_ci."""
        return sum(self.m[i] * self.g0 * J[1] for i, J in enumerate(self._com_jacobians(q)))

    def nullspace_projector(self, q) -> np.ndarray:
        """I − J_x⁺J_x at each row of ``q`` (shape (n, 3, 3))."""
        q = np.atleast_2d(q)
        out = np.empty((len(q), 3, 3))
        for i, qi in enumerate(q):
            J = self.jacobian(qi)
            out[i] = np.eye(3) - np.linalg.pinv(J) @ J
        return out


@dataclass(frozen=True)
class ReachGains:
    k: float = 50.0                                 #: task-space stiffness [N/m]
    c: float = 0.5                                  #: joint damping [N m s/rad]
    x_d: tuple[float, float] = (0.0, 0.0)           #: target of the tip [m]


@dataclass
class ReachController(DampingWork, Controller):
    """u = g(q) − c q̇ − J_xᵀ k (x − x_d), with the measured tip position x."""

    gains: ReachGains = field(default_factory=ReachGains)
    model: Arm3 = field(default_factory=Arm3)
    reads: tuple[str, ...] = Q + QD + ("x", "y")
    writes: tuple[str, ...] = U
    units: dict = field(default_factory=lambda: {**{n: "rad" for n in Q}, **{n: "rad/s" for n in QD},
                                                 **{n: "N.m" for n in U}, "x": "m", "y": "m"})
    signal_names: tuple[str, ...] = ("W_c",)        #: ∫ c q̇ᵀq̇ dt, the energy the damping took out
    fault: str = "none"                             #: "flip_damping" for the checks' self-test
    QD_SLICE = slice(3, 6)

    def __call__(self, t: float, y: np.ndarray) -> np.ndarray:
        g = self.gains
        self._start(y)
        c = -g.c if self.fault == "flip_damping" else g.c
        return np.array(reach_law(self.model, y.tolist(), g.k, c, g.x_d))


def reach_law(model: Arm3, y, k, c, x_d, mt=math) -> list:
    """u = g(q) − c q̇ − J_xᵀ k (x − x_d) for one sample y = (q, q̇, x, y), in scalars.

    The same g(q) and J_x as :meth:`Arm3.gravity` and :meth:`Arm3.jacobian`; with ``mt=casadi``
    and symbols it is the controller FMU's law (``python -m harness build --models`` this folder).
    """
    q, qd, pos = y[0:3], y[3:6], y[6:8]
    th = (q[0], q[0] + q[1], q[0] + q[1] + q[2])
    s, co = [mt.sin(a) for a in th], [mt.cos(a) for a in th]
    l, m, g0 = model.l, model.m, model.g0
    ex, ey = k * (pos[0] - x_d[0]), k * (pos[1] - x_d[1])
    u = []
    for j in range(3):
        gj = 0.0                               # ∂/∂q_j of Σ m_i g0 y_ci, y_ci at mid-length of link i
        for i in range(j, 3):
            for kk in range(j, i + 1):
                gj = gj + m[i] * g0 * l[kk] * (0.5 if kk == i else 1.0) * co[kk]
        jx = -sum(l[kk] * s[kk] for kk in range(j, 3))
        jy = sum(l[kk] * co[kk] for kk in range(j, 3))
        u.append(gj - c * qd[j] - (jx * ex + jy * ey))
    return u


def _reach_fmu_law(y, p, I, mt):
    model = Arm3(l=(p["l[1]"], p["l[2]"], p["l[3]"]), m=(p["m[1]"], p["m[2]"], p["m[3]"]), g0=p["g0"])
    v = [y[n] for n in Q + QD + ("x", "y")]
    u = reach_law(model, v, p["k"], p["c"], (p["x_d[1]"], p["x_d[2]"]), mt)
    return u, [p["c"] * sum(x * x for x in v[3:6])], [0.0]


def _reach_python(p) -> "ReachController":
    return ReachController(gains=ReachGains(k=p["k"], c=p["c"], x_d=(p["x_d[1]"], p["x_d[2]"])),
                           model=Arm3(l=(p["l[1]"], p["l[2]"], p["l[3]"]), m=(p["m[1]"], p["m[2]"], p["m[3]"]),
                                      g0=p["g0"]))


def _reach_parameters(s) -> dict:
    g, a = s.gains(), Arm3()
    return {"k": g.k, "c": g.c, "x_d[1]": g.x_d[0], "x_d[2]": g.x_d[1], "g0": a.g0,
            **{f"l[{i + 1}]": v for i, v in enumerate(a.l)}, **{f"m[{i + 1}]": v for i, v in enumerate(a.m)}}


_A, _RG = Arm3(), ReachGains()
REACH_FMU = ControllerFMU(
    name="PlanarReachLaw",
    description="u = g(q) - c qd - Jx^T k (x - x_d) for the planar 3-joint arm",
    inputs=tuple(Signal(n, "rad", f"joint angle {n}") for n in Q)
    + tuple(Signal(n, "rad/s", f"joint rate {n}") for n in QD)
    + (Signal("x", "m", "tip x"), Signal("y", "m", "tip y")),
    outputs=tuple(Signal(n, "N.m", f"joint torque {n}") for n in U),
    integrals=(Signal("W_c", "J", "∫ c q̇ᵀq̇ dt (trapezoid per step)"),),
    parameters=(Parameter("k", _RG.k, "N/m", "task-space stiffness"),
                Parameter("c", _RG.c, "N.m.s/rad", "joint damping"),
                Parameter("x_d[1]", 0.5, "m", "target x"), Parameter("x_d[2]", 0.1, "m", "target y"),
                *(Parameter(f"l[{i + 1}]", v, "m", f"nominal length of link {i + 1}") for i, v in enumerate(_A.l)),
                *(Parameter(f"m[{i + 1}]", v, "kg", f"nominal mass of link {i + 1}") for i, v in enumerate(_A.m)),
                Parameter("g0", _A.g0, "m/s2", "gravity")),
    law=_reach_fmu_law, python=_reach_python, parameters_of=_reach_parameters,
    implements=lambda s: s.controller.fault == "none")


@with_config(FORBID)
@dataclass(frozen=True)
class ReachControllerSpec:
    k: Positive = 50.0
    c: Positive = 0.5
    #: x_d = x(q(0)) + target_offset; ignored when x_d is given
    target_offset: Vec2 = (0.10, -0.05)
    x_d: Vec2 | None = None
    fault: Literal["none", "flip_damping"] = "none"


@with_config(FORBID)
@dataclass(frozen=True)
class ReachScenario(ScenarioBase):
    """One run of the planar arm reaching x_d."""

    system: ClassVar[str] = "planar_reach"
    INITIAL: ClassVar[dict[str, str]] = {"q": "q0", "qd": "qd0"}

    model: str = "PlanarReach"
    horizon: Positive = 10.0
    step: Positive = 1e-3
    controller: ReachControllerSpec = field(default_factory=ReachControllerSpec)
    q0: Vec3 = Q0
    qd0: Vec3 = (0.0, 0.0, 0.0)

    def arm(self) -> Arm3:
        p, d = self.plant, Arm3()
        return Arm3(l=tuple(p.get(f"l{i}", d.l[i - 1]) for i in (1, 2, 3)),
                    m=tuple(p.get(f"m{i}", d.m[i - 1]) for i in (1, 2, 3)), g0=p.get("g0", d.g0))

    def target(self) -> tuple[float, float]:
        cs = self.controller
        if cs.x_d is not None:
            return tuple(cs.x_d)
        x0 = Arm3().tip(np.asarray(self.q0))
        return (float(x0[0] + cs.target_offset[0]), float(x0[1] + cs.target_offset[1]))

    def gains(self) -> ReachGains:
        return ReachGains(k=self.controller.k, c=self.controller.c, x_d=self.target())

    def make_controller(self) -> Controller:
        return ReachController(gains=self.gains(), fault=self.controller.fault)

    def start_values(self) -> dict[str, float]:
        return {**self.joint_start_values(), **self.plant}

    def state_names(self) -> tuple[str, ...]:
        return Q + QD

    def validate(self) -> None:
        """Refuse, in one line, a target the arm cannot reach: farther from its base than its links."""
        x_d, reach = self.target(), sum(self.arm().l)
        if math.hypot(*x_d) > reach:
            raise ScenarioError(f"{self.source or self.name}: x_d = ({x_d[0]:.4g}, {x_d[1]:.4g}) m is out of reach: "
                                f"|x_d| = {math.hypot(*x_d):.4g} m > l1 + l2 + l3 = {reach:.4g} m")


# ---- checks: the bench's generic checks with this system's signals ----------------------------
def energy(r, s: ReachScenario) -> np.ndarray:
    """E = ½q̇ᵀHq̇ + ½k|x − x_d|²."""
    g = s.gains()
    return r["Ekin"] + 0.5 * g.k * ((r["x"] - g.x_d[0]) ** 2 + (r["y"] - g.x_d[1]) ** 2)


WORK = ("Ekin", "Epot", "W_in", "qd2int[1]", "qd2int[2]", "qd2int[3]")
_ENERGY = "its energy cannot be accounted for"


def energy_balance(r, s: ReachScenario, th: dict):
    """Ekin + Epot against W_in (no damping or constraint work in this plant)."""
    z = np.zeros(len(r.t))
    return C.energy_balance(r.t, r["Ekin"] + r["Epot"], r["W_in"], z, z, th, tolerance=s.tolerance)


def lyapunov(r, s: ReachScenario, th: dict):
    """E split exactly: −c Σ∫q̇ᵢ² dissipated, the held input's work against u = g − c q̇ − J_xᵀkΔx,
    whose q̇ᵀu is d/dt(P̂ − ½k|Δx|²) − c q̇ᵀq̇, and the model-error work ΔP̂ − ΔP."""
    g = s.gains()
    q = r.stack(Q)
    c = -g.c if s.controller.fault == "flip_damping" else g.c
    D = c * sum(r[f"qd2int[{i}]"] for i in (1, 2, 3))
    P_hat = np.array([Arm3().potential(qi) for qi in q])            # the controller's nominal model
    VK = 0.5 * g.k * ((r["x"] - g.x_d[0]) ** 2 + (r["y"] - g.x_d[1]) ** 2)
    W_law = (P_hat - P_hat[0]) - D - (VK - VK[0])                     # ∫q̇ᵀu_c dt
    G = (P_hat - P_hat[0]) - (r["Epot"] - r["Epot"][0])
    z = np.zeros(len(r.t))
    return C.lyapunov_split(r.t, energy(r, s), D, r["W_in"] - W_law, z, th, model_work=G,
                            tolerance=s.tolerance, label="E", sym="E")


def reach(r, s: ReachScenario, th: dict):
    """x → x_d at rest, on the whole time series: the check reports the settle time, and a run
    not settled yet is continued (up to the scenario's max_horizon) or judged by its tail."""
    g = s.gains()
    qd = r.stack(QD)
    finals = {"x_err": r["x"] - g.x_d[0], "y_err": r["y"] - g.x_d[1], "qd_norm": np.linalg.norm(qd, axis=1)}
    return C.converges(r.t, finals, "reach", th, error=np.hypot(r["x"] - g.x_d[0], r["y"] - g.x_d[1]))


def nullspace(r, s: ReachScenario, th: dict):
    return C.nullspace(r.t, r.stack(Q), r.stack(QD), Arm3().nullspace_projector, th)


def speed(r, s: ReachScenario, th: dict):
    """The joints' speed bounded (the rate of q, from the plant's own q̇)."""
    return C.rate_bounded(r.t, {n: r[n] for n in Q}, "speed.max_qd", th, rates={n: r[d] for n, d in zip(Q, QD)},
                          name="speed", unit="rad/s")


#: the checks of a planar-reach run, in report order (after ``run``)
CHECKS = (
    Check("energy_balance", energy_balance, signals=WORK, missing=_ENERGY),
    Check("lyapunov", lyapunov, signals=WORK, missing=_ENERGY),
    Check("reach", reach, needs_complete=True),
    Check("nullspace", nullspace),
    Check("speed", speed),
    Check("stability", C.stability, linearised=True),
)


# ---- Monte-Carlo sampling ---------------------------------------------------------------------
def sample(spec, i: int) -> dict:
    """q uniform in a ball of radius r around q(0); q̇ with ½q̇ᵀHq̇ uniform in what E(0) ≤ δ² leaves."""
    rng = np.random.default_rng([spec.seed, i])
    base = spec.base
    arm = Arm3()
    q0, xd = np.asarray(base.q0, float), np.asarray(base.target())
    k = base.controller.k
    for tries in range(1, 101):
        d = rng.normal(size=3)
        q = q0 + spec.r * rng.uniform() ** (1 / 3) * d / np.linalg.norm(d)
        dx = arm.tip(q) - xd
        budget = spec.delta ** 2 - 0.5 * k * dx @ dx
        if budget > 0:
            break
    else:
        raise ValueError(f"sample {i}: no state with E(0) <= {spec.delta}^2 within r = {spec.r}")
    v = rng.normal(size=3)
    H = arm.inertia(q)
    qd = v * math.sqrt(2 * rng.uniform() * budget / (v @ H @ v))
    row = {"run_id": i, "seed": spec.seed, "tries": tries, "h": base.step,
           "E0": float(0.5 * qd @ H @ qd + 0.5 * k * dx @ dx), "dq_norm": float(np.linalg.norm(q - q0))}
    row.update({f"q0_{j + 1}": float(q[j]) for j in range(3)})
    row.update({f"qd0_{j + 1}": float(qd[j]) for j in range(3)})
    return row


def scenario_of(spec, row: dict) -> ReachScenario:
    base = spec.base
    return replace(base, name=f"{spec.name}#{row['run_id']}",
                   controller=replace(base.controller, x_d=tuple(base.target())),
                   q0=tuple(row[f"q0_{j}"] for j in (1, 2, 3)), qd0=tuple(row[f"qd0_{j}"] for j in (1, 2, 3)))


# ---- report -----------------------------------------------------------------------------------
def plots(records, out: Path) -> list:
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    for rec in records:
        r, s = rec.result, rec.scenario
        g = s.gains()
        axes[0, 0].plot(r.t, r["x"] - g.x_d[0], label=s.name)
        axes[0, 1].plot(r.t, r["y"] - g.x_d[1], label=s.name)
        axes[1, 0].plot(r.t, np.linalg.norm(r.stack(QD), axis=1), label=s.name)
        axes[1, 1].semilogy(r.t, np.maximum(energy(r, s), 1e-16), label=s.name)
    path = finish_grid(plt, fig, axes, ("x − x_d [m]", "y − y_d [m]", "‖q̇‖ [rad/s]", "E [J]"),
                       out / "planar_reach_signals.svg")
    return [("Planar reach: tip error, joint speed and E = ½q̇ᵀHq̇ + ½k|Δx|² of each run", path)]


def notes(records) -> list:
    return ["Planar reach (examples/planar_reach, a user's system): lyapunov — E = ½q̇ᵀHq̇ + ½k|x − x_d|² "
            "non-increasing with dE/dt = −c|q̇|²; reach — x → x_d at rest at the end of the horizon (the 1-D set of "
            "such configurations); nullspace — share of joint motion in the null space of J_x; stability — poles of "
            "the loop linearised at the final state, one zero mode along the set."]


SYSTEM = System(
    name="planar_reach",
    model="PlanarReach",
    scenario=ReachScenario,
    checks=CHECKS,
    model_file=HERE / "PlanarReach.mo",
    thresholds={"reach.x_err": 1e-4, "reach.y_err": 1e-4, "reach.qd_norm": 1e-3, "speed.max_qd": 20.0},
    sample=sample,
    scenario_of=scenario_of,
    plots=plots,
    notes=notes,
    mc_histograms=(("settle time (2 %)", "reach.settle_2pct_s", "settle time (2 %) [s]", False),
                   ("sampling work / dissipation", "lyapunov.S_over_D_max", "max S(t)/D(t)", True),
                   ("null-space share", "nullspace.metric", "∫‖(I − J⁺J)q̇‖ / ∫‖q̇‖", False)),
    mc_scatter=(("dq_norm", "E0", "‖q(0) − q⁰‖ [rad]", "E(0) [J]", "initial states with E(0) ≤ δ²", 1.0),
                ("q0_2", "q0_3", "q2(0) [rad]", "q3(0) [rad]", "initial joint angles", 1.0)),
    mc_energy="E0",
    mc_state=("q0_1", "q0_2", "q0_3", "qd0_1", "qd0_2", "qd0_3"),
    mc_text=lambda spec: (f"q(0) uniform within r = {spec.r:g} rad of q⁰, q̇(0) random with E(0) ≤ δ² = "
                          f"{spec.delta ** 2:g} J"),
    controller_fmus=(REACH_FMU,),
)
