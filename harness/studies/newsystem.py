"""``python -m harness new-system NAME [--joints N]``: a working system folder to edit.

It writes ``NAME/`` with

    <Model>.mo        an N-joint planar arm in the vertical plane (uniform rods, relative joint
                      angles, gravity along -y) with the power-flow outputs the generic checks
                      need (W_in, Ekin, Epot, qd2int[i]) and the tip x, y
    system.py         the System: the nominal model in numpy, the law
                      u = g(q) - c qd - J_x' k (x - x_d), its checks (energy balance, the exact
                      Lyapunov split, reach, null space, stability), a Monte-Carlo sampler
    NAME.toml         a scenario (``python -m harness verify NAME/NAME.toml``)
    mc_NAME.toml      a 20-run Monte-Carlo study (``python -m harness mc NAME/mc_NAME.toml``)
    README.md         what each file is and the commands

``verify`` passes the scenario as written; a flipped damping fails it (tested). The Modelica
equations are written out for the given N (no loops over links), so the model reads as the
textbook's Lagrange equations in absolute link angles.
"""
from __future__ import annotations

import keyword
import re
import string
from pathlib import Path

from harness.base.errors import BenchError

__all__ = ["NewSystemError", "new_system", "model_name"]


class NewSystemError(BenchError, ValueError):
    """A name or folder ``new-system`` cannot use (nothing is written)."""


def model_name(name: str) -> str:
    """``my_arm`` -> ``MyArm`` (the Modelica model and FMU name)."""
    return "".join(p[:1].upper() + p[1:] for p in name.split("_") if p)


def _links(n: int) -> tuple[list[float], list[float], list[float]]:
    """Lengths [m], masses [kg] and the start posture [rad] of an n-link arm: 0.7 m long in all,
    lighter links outwards, bent so that the start is far from a singular (stretched) posture."""
    w = [1.0 - 0.5 * i / max(1, n - 1) for i in range(n)]
    lengths = [round(0.7 * wi / sum(w), 4) for wi in w]
    masses = [round(1.2 * wi, 3) for wi in w]
    q0 = [1.2] + [round(-1.5 / (n - 1), 4)] * (n - 1) if n > 1 else [1.2]
    return lengths, masses, q0


def modelica(model: str, n: int, lengths, masses, q0) -> str:
    """The plant: Lagrange's equations of the n-link arm in absolute link angles."""
    r = range(1, n + 1)
    out = [f"model {model}",
           f'  "{n}-joint planar arm in the vertical x-y plane (y up, gravity along -y), written by '
           f'python -m harness new-system"', "",
           "  // ---- links: uniform rods, centre of mass at mid-length, inertia m l^2/12 about it ----"]
    out += [f'  parameter Real l{i}(unit = "m") = {lengths[i - 1]!r} "Length of link {i}";' for i in r]
    out += [f'  parameter Real m{i}(unit = "kg") = {masses[i - 1]!r} "Mass of link {i}";' for i in r]
    out += ['  parameter Real g0(unit = "m/s2") = 9.81 "Gravitational acceleration, along -y";', "",
            "  // ---- input, states, outputs ----",
            f'  input Real u[{n}](each unit = "N.m") "Joint torques";',
            f'  output Real q[{n}](each unit = "rad", start = {{{", ".join(repr(v) for v in q0)}}}, each fixed = true) '
            '"Relative joint angles, q1 from +x";',
            f'  output Real qd[{n}](each unit = "rad/s", start = {{{", ".join("0" for _ in r)}}}, each fixed = true) '
            '"Joint angular velocities";',
            '  output Real x(unit = "m") "Tip position x";',
            '  output Real y(unit = "m") "Tip position y";',
            """  output Real Ekin(unit = "J") "Kinetic energy 1/2 qd' H(q) qd";""",
            '  output Real Epot(unit = "J") "Potential energy of gravity (zero at y = 0)";',
            """  output Real W_in(unit = "J", start = 0, fixed = true) "Work of the joint torques since t = 0, """
            """integral of qd'u dt";""",
            f'  output Real qd2int[{n}](each unit = "rad2/s", start = {{{", ".join("0" for _ in r)}}}, '
            'each fixed = true) "Integral of qd_i^2 dt since t = 0";', "",
            "  // ---- absolute link angles, rates, accelerations, generalised forces ----"]
    out += [f'  Real th{i}(unit = "rad") "Absolute angle of link {i} from +x";' for i in r]
    out += [f'  Real w{i}(unit = "rad/s") "Absolute angular rate of link {i}";' for i in r]
    out += [f'  Real a{i}(unit = "rad/s2") "Absolute angular acceleration of link {i}";' for i in r]
    out += [f'  Real tau{i}(unit = "N.m") "Generalised force on the absolute angle of link {i}";' for i in r]
    out += ["", "protected"]
    for i in r:
        beyond = " + ".join(f"m{k}" for k in range(i + 1, n + 1))
        tail = f" + ({beyond}) * l{i} ^ 2" if beyond else ""
        out.append(f'  parameter Real M{i}{i}(unit = "kg.m2") = m{i} * l{i} ^ 2 / 12 + m{i} * (l{i} / 2) ^ 2{tail} '
                   f'"Inertia coefficient of link {i}";')
    for i in r:
        for j in range(i + 1, n + 1):
            beyond = " + ".join(f"m{k}" for k in range(j + 1, n + 1))
            arm = f"(m{j} * l{j} / 2 + ({beyond}) * l{j})" if beyond else f"m{j} * l{j} / 2"
            out.append(f'  parameter Real M{i}{j}(unit = "kg.m2") = {arm} * l{i} '
                       f'"Coupling coefficient of links {i} and {j}";')
    for i in r:
        beyond = " + ".join(f"m{k}" for k in range(i + 1, n + 1))
        arm = f"(m{i} * l{i} / 2 + ({beyond}) * l{i})" if beyond else f"m{i} * l{i} / 2"
        out.append(f'  parameter Real G{i}(unit = "N.m") = {arm} * g0 "Gravity coefficient of link {i}";')
    out += ["", "equation", "  // th_i = q1 + ... + qi, and its rates"]
    for i in r:
        out.append(f"  th{i} = {' + '.join(f'q[{k}]' for k in range(1, i + 1))};")
        out.append(f"  w{i} = {' + '.join(f'qd[{k}]' for k in range(1, i + 1))};")
        out.append(f"  a{i} = {' + '.join(f'der(qd[{k}])' for k in range(1, i + 1))};")
    out += [f"  for i in 1:{n} loop", "    der(q[i]) = qd[i];", "  end for;",
            "  // the joint torques as generalised forces on the absolute angles (u'qd = tau'w)"]
    for i in r:
        out.append(f"  tau{i} = u[{i}] - u[{i + 1}];" if i < n else f"  tau{i} = u[{i}];")
    out.append("  // Lagrange: sum_j M_ij (cos(th_i - th_j) a_j + sin(th_i - th_j) w_j^2) + G_i cos(th_i) = tau_i")

    def m(i, j):
        return f"M{min(i, j)}{max(i, j)}"

    for i in r:
        terms = [f"{m(i, j)} * a{j}" if i == j else f"{m(i, j)} * (cos(th{i} - th{j}) * a{j} + sin(th{i} - th{j}) * "
                 f"w{j} ^ 2)" for j in r]
        out.append(f"  {' + '.join(terms)} + G{i} * cos(th{i}) = tau{i};")
    out += ["  // tip, energies and power flows: d(Ekin + Epot)/dt = qd'u",
            f"  x = {' + '.join(f'l{i} * cos(th{i})' for i in r)};",
            f"  y = {' + '.join(f'l{i} * sin(th{i})' for i in r)};"]
    kin = [f"0.5 * M{i}{i} * w{i} ^ 2" for i in r]
    kin += [f"M{i}{j} * cos(th{i} - th{j}) * w{i} * w{j}" for i in r for j in range(i + 1, n + 1)]
    out += [f"  Ekin = {' + '.join(kin)};", f"  Epot = {' + '.join(f'G{i} * sin(th{i})' for i in r)};",
            f"  der(W_in) = {' + '.join(f'qd[{i}] * u[{i}]' for i in r)};",
            f"  for i in 1:{n} loop", "    der(qd2int[i]) = qd[i] ^ 2;", "  end for;", "",
            "  annotation(experiment(StartTime = 0, StopTime = 10, Tolerance = 1e-8, Interval = 1e-3));",
            f"end {model};", ""]
    return "\n".join(out)


_SYSTEM = string.Template('''"""$title: a $n-joint planar arm reaching a point in the vertical plane.

Written by ``python -m harness new-system $name --joints $n``: yours to edit. The plant is
``$model.mo``; the law is the sensory feedback

    u = g(q) - c qd - J_x(q)' k (x - x_d)

with E = 1/2 qd'H(q)qd + 1/2 k |x - x_d|^2 falling as dE/dt = -c |qd|^2, so the loop settles
on the set of postures with x = x_d at rest (of dimension $n - 2): the redundancy is resolved
by the dynamics, with no performance index. Every name used from the bench is in
``harness.plugin``; the checks and what they read are listed in the docs' reference.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np
from pydantic import with_config

from harness import checks as C
from harness.plugin import FORBID, Check, Controller, DampingWork, Positive, ScenarioBase, ScenarioError, System, Vec2

HERE = Path(__file__).resolve().parent
N = $n
Q = tuple(f"q[{i}]" for i in range(1, N + 1))
QD = tuple(f"qd[{i}]" for i in range(1, N + 1))
U = tuple(f"u[{i}]" for i in range(1, N + 1))
L = np.array($lengths)        # link lengths [m]: the controller's nominal model (as in $model.mo)
M = np.array($masses)        # link masses [kg]
G0 = 9.81                     # gravity [m/s2], along -y
Q0 = $q0


# ---- the nominal model, in numpy ---------------------------------------------------------------
def tip(q) -> np.ndarray:
    """(x, y) of the tip; th = cumsum(q) are the absolute link angles."""
    th = np.cumsum(q)
    return np.array([L @ np.cos(th), L @ np.sin(th)])


def jacobian(q) -> np.ndarray:
    """J_x = d(x, y)/dq, 2 x N: joint j turns every link k >= j."""
    th = np.cumsum(q)
    return np.array([-np.cumsum((L * np.sin(th))[::-1])[::-1], np.cumsum((L * np.cos(th))[::-1])[::-1]])


GK = np.array([G0 * L[k] * (M[k] / 2 + M[k + 1:].sum()) for k in range(N)])   # P = sum_k GK_k sin th_k


def potential(q) -> float:
    return float(GK @ np.sin(np.cumsum(q)))


def gravity(q) -> np.ndarray:
    """g(q) = dP/dq: joint j carries the links k >= j."""
    return np.cumsum((GK * np.cos(np.cumsum(q)))[::-1])[::-1]


def nullspace_projector(q) -> np.ndarray:
    """I - J_x^+ J_x at each row of ``q`` (shape (n, N, N)): the joint motion that leaves x still."""
    out = []
    for qi in np.atleast_2d(q):
        J = jacobian(qi)
        out.append(np.eye(N) - np.linalg.pinv(J) @ J)
    return np.array(out)


# ---- the law -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Gains:
    k: float = 50.0                         #: task-space stiffness [N/m]
    c: float = 0.5                          #: joint damping [N m s/rad]
    x_d: tuple[float, float] = (0.0, 0.0)   #: target of the tip [m]


@dataclass
class ReachLaw(DampingWork, Controller):
    """u = g(q) - c qd - J_x' k (x - x_d), with the measured tip position x (sensory feedback)."""

    gains: Gains = field(default_factory=Gains)
    reads: tuple[str, ...] = Q + QD + ("x", "y")       # the plant outputs it measures, by name
    writes: tuple[str, ...] = U                        # the plant inputs it sets
    units: dict = field(default_factory=lambda: {**{n: "rad" for n in Q}, **{n: "rad/s" for n in QD},
                                                 **{n: "N.m" for n in U}, "x": "m", "y": "m"})
    signal_names: tuple[str, ...] = ("W_c",)           # DampingWork: W_c = int c qd'qd dt
    fault: str = "none"                                # "flip_damping": the checks must fail
    QD_SLICE = slice(N, 2 * N)                         # where qd is in the measurements

    def __call__(self, t: float, y: np.ndarray) -> np.ndarray:
        g = self.gains
        self._start(y)
        c = -g.c if self.fault == "flip_damping" else g.c
        q, qd, x = y[:N], y[N:2 * N], y[2 * N:2 * N + 2]
        return gravity(q) - c * qd - jacobian(q).T @ (g.k * (x - np.asarray(g.x_d)))


# ---- the scenario file's schema ----------------------------------------------------------------
@with_config(FORBID)
@dataclass(frozen=True)
class LawSpec:
    """``[controller]``: gains, and the target as an offset from the start (or x_d itself)."""

    k: Positive = 50.0
    c: Positive = 0.5
    target_offset: Vec2 = (0.10, -0.05)     #: x_d = x(q(0)) + target_offset, unless x_d is given
    x_d: Vec2 | None = None
    fault: Literal["none", "flip_damping"] = "none"


@with_config(FORBID)
@dataclass(frozen=True)
class Scenario(ScenarioBase):
    """One run of the arm reaching x_d."""

    system: ClassVar[str] = "$name"
    INITIAL: ClassVar[dict[str, str]] = {"q": "q0", "qd": "qd0"}   # [initial] q, qd

    model: str = "$model"
    horizon: Positive = 10.0
    step: Positive = 1e-3
    controller: LawSpec = field(default_factory=LawSpec)
    q0: tuple[float, ...] = tuple(Q0)
    qd0: tuple[float, ...] = (0.0,) * N

    def target(self) -> tuple[float, float]:
        cs = self.controller
        if cs.x_d is not None:
            return (float(cs.x_d[0]), float(cs.x_d[1]))
        x0 = tip(np.asarray(self.q0))
        return (float(x0[0] + cs.target_offset[0]), float(x0[1] + cs.target_offset[1]))

    def gains(self) -> Gains:
        return Gains(k=self.controller.k, c=self.controller.c, x_d=self.target())

    def make_controller(self) -> Controller:
        return ReachLaw(gains=self.gains(), fault=self.controller.fault)

    def start_values(self) -> dict[str, float]:
        return {**self.joint_start_values(), **self.plant}

    def state_names(self) -> tuple[str, ...]:
        return Q + QD

    def validate(self) -> None:
        if len(self.q0) != N or len(self.qd0) != N:
            raise ScenarioError(f"{self.source or self.name}: [initial] q and qd need {N} values each")
        if math.hypot(*self.target()) > L.sum():
            raise ScenarioError(f"{self.source or self.name}: x_d = {self.target()} m is out of reach "
                                f"(the links are {L.sum():.4g} m long)")


# ---- checks: the bench's generic checks on this system's signals --------------------------------
WORK = ("Ekin", "Epot", "W_in") + tuple(f"qd2int[{i}]" for i in range(1, N + 1))


def energy(r, s: Scenario) -> np.ndarray:
    """E = 1/2 qd'H qd + 1/2 k |x - x_d|^2, the Lyapunov-like function."""
    g = s.gains()
    return r["Ekin"] + 0.5 * g.k * ((r["x"] - g.x_d[0]) ** 2 + (r["y"] - g.x_d[1]) ** 2)


def energy_balance(r, s: Scenario, th: dict):
    """The plant's energy Ekin + Epot against the work W_in of its torques."""
    z = np.zeros(len(r.t))
    return C.energy_balance(r.t, r["Ekin"] + r["Epot"], r["W_in"], z, z, th, tolerance=s.tolerance)


def lyapunov(r, s: Scenario, th: dict):
    """E(t) - E(0) split exactly into the damping's -c int|qd|^2 dt, the work of the held input
    against the law's (the sampling), and the model-error work; E must not rise beyond that."""
    g = s.gains()
    c = -g.c if s.controller.fault == "flip_damping" else g.c
    D = c * sum(r[f"qd2int[{i}]"] for i in range(1, N + 1))
    P_hat = np.array([potential(qi) for qi in r.stack(Q)])
    VK = 0.5 * g.k * ((r["x"] - g.x_d[0]) ** 2 + (r["y"] - g.x_d[1]) ** 2)
    W_law = (P_hat - P_hat[0]) - D - (VK - VK[0])       # int qd'u dt of the continuous law
    model_work = (P_hat - P_hat[0]) - (r["Epot"] - r["Epot"][0])
    z = np.zeros(len(r.t))
    return C.lyapunov_split(r.t, energy(r, s), D, r["W_in"] - W_law, z, th, model_work=model_work,
                            tolerance=s.tolerance, label="E", sym="E")


def reach(r, s: Scenario, th: dict):
    """x -> x_d at rest (thresholds reach.x_err, reach.y_err, reach.qd_norm)."""
    g = s.gains()
    finals = {"x_err": r["x"] - g.x_d[0], "y_err": r["y"] - g.x_d[1],
              "qd_norm": np.linalg.norm(r.stack(QD), axis=1)}
    return C.converges(r.t, finals, "reach", th, error=np.hypot(r["x"] - g.x_d[0], r["y"] - g.x_d[1]))


def nullspace(r, s: Scenario, th: dict):
    """The share of joint motion in the null space of J_x (the redundant direction)."""
    return C.nullspace(r.t, r.stack(Q), r.stack(QD), nullspace_projector, th)


CHECKS = (
    Check("energy_balance", energy_balance, signals=WORK),
    Check("lyapunov", lyapunov, signals=WORK),
    Check("reach", reach, needs_complete=True),
    Check("nullspace", nullspace),
    Check("stability", C.stability, linearised=True),
)


# ---- Monte-Carlo sampling: the study's [sampling] r and delta, its seed ---------------------------
def sample(spec, i: int) -> dict:
    """Run i: q(0) uniform within +-r [rad] of the scenario's, qd(0) normal with sd delta [rad/s]."""
    rng = np.random.default_rng([spec.seed, i])
    q = np.asarray(spec.base.q0, float) + spec.r * rng.uniform(-1.0, 1.0, N)
    qd = spec.delta * rng.normal(size=N)
    return {"run_id": i, "seed": spec.seed, **{f"q0_{j + 1}": float(q[j]) for j in range(N)},
            **{f"qd0_{j + 1}": float(qd[j]) for j in range(N)}}


def scenario_of(spec, row: dict) -> Scenario:
    base = spec.base
    return replace(base, name=f"{spec.name}#{row['run_id']}",
                   controller=replace(base.controller, x_d=base.target()),
                   q0=tuple(row[f"q0_{j}"] for j in range(1, N + 1)),
                   qd0=tuple(row[f"qd0_{j}"] for j in range(1, N + 1)))


SYSTEM = System(
    name="$name",
    model="$model",
    scenario=Scenario,
    checks=CHECKS,
    model_file=HERE / "$model.mo",
    thresholds={"reach.x_err": 1e-4, "reach.y_err": 1e-4, "reach.qd_norm": 1e-3},
    sample=sample,
    scenario_of=scenario_of,
    mc_state=tuple(f"q0_{j}" for j in range(1, N + 1)) + tuple(f"qd0_{j}" for j in range(1, N + 1)),
)
''')

_SCENARIO = string.Template('''# A run of $name: the $n-joint arm reaches x_d = x(q(0)) + target_offset.
# python -m harness verify $folder/$name.toml
system = "."                 # this folder: system.py defines SYSTEM
name = "$name"
description = "$n-joint planar arm: k = 50 N/m, c = 0.5 N m s/rad, 10 s"
model = "$model"
horizon = 10.0
step = 1e-4
tolerance = 1e-8
record_every = 10

[controller]
k = 50.0
c = 0.5
target_offset = [0.10, -0.05]

[initial]
q = $q0
qd = $qd0
''')

_STUDY = string.Template('''# 20 runs of $name from random initial states around the scenario's.
# python -m harness mc $folder/mc_$name.toml
name = "mc_$name"
description = "$name: 20 initial states, q(0) within 0.05 rad, qd(0) with sd 0.05 rad/s"
scenario = "$name.toml"
runs = 20
seed = 1

[sampling]
r = 0.05        # system.py's sample(): q(0) uniform within +-r of the scenario's [rad]
delta = 0.05    # and qd(0) normal with standard deviation delta [rad/s]

[gate]
max_fail_fraction = 0.0
''')

_README = string.Template('''# $name

A $n-joint planar arm for the manifold-stability bench, written by
`python -m harness new-system $name --joints $n`. Edit it.

- `$model.mo`: the plant in Modelica, Lagrange's equations in absolute link angles, with
  the outputs the checks read (`W_in`, `Ekin`, `Epot`, `qd2int[i]`, `x`, `y`);
- `system.py`: the `System`, with the nominal model, the law
  u = g(q) - c qd - J_x' k (x - x_d), the scenario schema, the checks, the Monte-Carlo sampler;
- `$name.toml`: a scenario; `mc_$name.toml`: a 20-run Monte-Carlo study.

```
python -m harness verify $folder/$name.toml          # one run, its checks, reports/$name/
python -m harness mc $folder/mc_$name.toml           # 20 runs, reports/mc_$name/
pytest --bench $folder/$name.toml                    # the same checks as pytest items
```

A flipped damping (`fault = "flip_damping"` under `[controller]`) must fail `lyapunov`.
''')


def new_system(name: str, joints: int = 3, parent: Path = Path(".")) -> Path:
    """Write the system folder ``parent/name`` and return it.

    Raises
    ------
    NewSystemError
        ``name`` is not a lower-case identifier, ``joints`` is not 2 to 8, or the folder exists
        and is not empty (nothing is overwritten).
    """
    if not re.fullmatch(r"[a-z][a-z0-9_]*", name or "") or keyword.iskeyword(name):
        raise NewSystemError(f"new-system: {name!r} is not a system name (lower-case letters, digits and _, "
                             "starting with a letter, e.g. my_arm)")
    if not 2 <= joints <= 8:
        raise NewSystemError(f"new-system: --joints {joints}: give 2 to 8 joints (2 is not redundant for a "
                             "point target, the arm then reaches it with no null space)")
    folder = Path(parent) / name
    if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
        raise NewSystemError(f"new-system: {folder} exists and is not empty; nothing was written "
                             "(choose another name or folder)")
    model = model_name(name)
    lengths, masses, q0 = _links(joints)
    shown = folder.as_posix()
    fields = dict(name=name, model=model, n=joints, lengths=repr(lengths), masses=repr(masses), q0=repr(q0),
                  qd0=repr([0.0] * joints), folder=shown, title=name.replace("_", " ").capitalize())
    files = {f"{model}.mo": modelica(model, joints, lengths, masses, q0),
             "system.py": _SYSTEM.substitute(fields),
             f"{name}.toml": _SCENARIO.substitute(fields),
             f"mc_{name}.toml": _STUDY.substitute(fields),
             "README.md": _README.substitute(fields)}
    folder.mkdir(parents=True, exist_ok=True)
    for fname, text in files.items():
        (folder / fname).write_text(text)
    return folder
