"""The handwriting robot exported by another tool: pythonfmu over the independent numpy
reference (``harness.reference.handwriting``: H from centre-of-mass Jacobians, complex-step
Coriolis terms, eq (1) with Baumgarte's eq (31) solved as one KKT system).

Nothing here comes from ``models/HandwritingRobot.mo`` or the bench's FMU runtime: doStep
integrates with classical Runge-Kutta (RK4), ``substeps`` per communication step. The
variable names are the Modelica model's, so the bench's controllers bind to it. Like the
Modelica model it integrates its power flows (W_in, W_damp, W_lambda, ∫q̇ᵢ²dt) as states.
"""
import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real

from harness.reference import handwriting as hw


class HandwritingRobotPy(Fmi2Slave):
    author = "bench tests"
    description = "4-joint handwriting robot, pythonfmu over the numpy reference, RK4 in doStep"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.P = hw.ArmParameters()
        self.s = np.r_[hw.Q0, np.zeros(4), np.zeros(7)]      # q, qd, W_in, W_damp, W_lambda, ∫qd_i^2
        self.u = np.zeros(4)
        self.substeps = 1
        self._lam = 0.0
        for i in range(4):
            self.register_variable(Real(f"u[{i + 1}]", causality=Fmi2Causality.input, start=0.0,
                                        getter=lambda i=i: float(self.u[i]),
                                        setter=lambda v, i=i: self.u.__setitem__(i, v)))
        for i in range(8):
            name = f"q[{i + 1}]" if i < 4 else f"qd[{i - 3}]"
            self.register_variable(Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                        initial=Fmi2Initial.exact, start=float(self.s[i]),
                                        getter=lambda i=i: float(self.s[i]),
                                        setter=lambda v, i=i: self.s.__setitem__(i, v)))
        outputs = {"x": lambda: self._tip()[0], "y": lambda: self._tip()[1], "z": lambda: self._tip()[2],
                   "phid": lambda: float(hw.constraint(self.s[:4], self.s[4:8], self.P)[2]),
                   "lambda": self._lambda,
                   "Ekin": lambda: float(0.5 * self.s[4:8] @ hw.inertia(self.s[:4], self.P) @ self.s[4:8]),
                   "Epot": lambda: hw.potential(self.s[:4], self.P),
                   "W_in": lambda: float(self.s[8]), "W_damp": lambda: float(self.s[9]),
                   "W_lambda": lambda: float(self.s[10]),
                   **{f"qd2int[{i + 1}]": (lambda i=i: float(self.s[11 + i])) for i in range(4)}}
        for name, getter in outputs.items():
            self.register_variable(Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                        initial=Fmi2Initial.calculated, getter=getter))
        self.register_variable(Real("substeps", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                    start=1.0, getter=lambda: float(self.substeps),
                                    setter=lambda v: setattr(self, "substeps", int(v))))

    def _tip(self):
        return hw.tip(self.s[:4], self.P)

    def _lambda(self):
        return float(hw.accelerations(self.s[:4], self.s[4:8], self.u, self.P)[1])

    def _f(self, s):
        q, qd = s[:4], s[4:8]
        qdd, lam = hw.accelerations(q, qd, self.u, self.P)
        phid = hw.constraint(q, qd, self.P)[2]
        return np.r_[qd, qdd, qd @ self.u, np.asarray(self.P.C0) @ qd ** 2, lam * phid, qd ** 2]

    def do_step(self, current_time, step_size):
        n = max(1, int(self.substeps))
        h = step_size / n
        s = self.s
        for _ in range(n):                       # classical RK4, inputs held
            k1 = self._f(s)
            k2 = self._f(s + 0.5 * h * k1)
            k3 = self._f(s + 0.5 * h * k2)
            k4 = self._f(s + h * k3)
            s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        self.s = s
        return bool(np.all(np.isfinite(s)))
