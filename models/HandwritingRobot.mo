model HandwritingRobot
  "4-joint handwriting robot whose pen is held on the paper by a holonomic constraint (Arimoto, Hashiguchi, Bae, eqs 1, 3, 4, 31)"

  // ---- Table 1: link parameters (uniform rods, centre of mass at mid-length) ----
  parameter Real l1(unit = "m") = 0.050 "Length of link 1 (vertical column)";
  parameter Real l2(unit = "m") = 0.080 "Length of link 2";
  parameter Real l3(unit = "m") = 0.050 "Length of link 3";
  parameter Real l4(unit = "m") = 0.030 "Length of link 4 (pen link)";
  parameter Real m1(unit = "kg") = 40.15e-3 "Mass of link 1";
  parameter Real m2(unit = "kg") = 64.24e-3 "Mass of link 2";
  parameter Real m3(unit = "kg") = 40.15e-3 "Mass of link 3";
  parameter Real m4(unit = "kg") = 24.09e-3 "Mass of link 4";
  parameter Real Ia1(unit = "kg.m2") = 0.067e-5 "Moment of inertia of link 1 about its own (vertical) axis";
  parameter Real Ia2(unit = "kg.m2") = 0.107e-5 "Moment of inertia of link 2 about its long axis";
  parameter Real Ia3(unit = "kg.m2") = 0.067e-5 "Moment of inertia of link 3 about its long axis";
  parameter Real Ia4(unit = "kg.m2") = 0.040e-5 "Moment of inertia of link 4 about its long axis";
  parameter Real It2(unit = "kg.m2") = 3.480e-5 "Transverse moment of inertia of link 2 about its centre of mass";
  parameter Real It3(unit = "kg.m2") = 0.870e-5 "Transverse moment of inertia of link 3 about its centre of mass";
  parameter Real It4(unit = "kg.m2") = 0.201e-5 "Transverse moment of inertia of link 4 about its centre of mass";
  parameter Real C0_1(unit = "N.m.s/rad") = 0 "Viscous damping of joint 1 (C0 of eq 1)";
  parameter Real C0_2(unit = "N.m.s/rad") = 0 "Viscous damping of joint 2 (C0 of eq 1)";
  parameter Real C0_3(unit = "N.m.s/rad") = 0 "Viscous damping of joint 3 (C0 of eq 1)";
  parameter Real C0_4(unit = "N.m.s/rad") = 0 "Viscous damping of joint 4 (C0 of eq 1)";
  parameter Real gamma_f(unit = "1/s") = 1000 "Baumgarte coefficient of the pen-on-paper constraint (eq 31)";
  parameter Real g0(unit = "m/s2") = 9.81 "Gravitational acceleration";

  // ---- inputs ----
  input Real u[4](each unit = "N.m") "Joint torques";

  // ---- states (start: CONVENTIONS.md posture, pen on the paper at (0, 0.0912) m) ----
  output Real q[4](each unit = "rad", start = {0, -1.221719190373, -1.593618307854, -0.326255155362}, each fixed = true) "Joint angles";
  output Real qd[4](each unit = "rad/s", start = {0, 0, 0, 0}, each fixed = true) "Joint angular velocities";

  // ---- power flows, integrated as states from t = 0 (the energy balance of any input) ----
  output Real W_in(unit = "J", start = 0, fixed = true) "Work of the joint torques u since t = 0, integral of qd'u dt";
  output Real W_damp(unit = "J", start = 0, fixed = true) "Energy taken out by the joint damping C0 since t = 0, integral of qd'C0 qd dt";
  output Real W_lambda(unit = "J", start = 0, fixed = true) "Work of the constraint force since t = 0, integral of lambda dphi/dt dt";
  output Real qd2int[4](each unit = "rad2/s", start = {0, 0, 0, 0}, each fixed = true) "Integral of qd_i^2 dt since t = 0 (the dissipation of a diagonal damping law c I is c sum qd2int)";

  // ---- outputs ----
  output Real x(unit = "m") "Pen tip position x (eq 3)";
  output Real y(unit = "m") "Pen tip position y (eq 3)";
  output Real z(unit = "m") "Pen tip height above the paper, the constraint phi (eq 3)";
  output Real phid(unit = "m/s") "Time derivative of the constraint, dphi/dt";
  output Real lambda(unit = "N") "Constraint force of the paper on the pen, > 0 when the pen presses (eq 1)";
  output Real Ekin(unit = "J") "Kinetic energy 1/2 qd' H(q) qd";
  output Real Epot(unit = "J") "Potential energy P(q) of gravity";

  // ---- internal variables ----
  Real p2(unit = "rad") "Absolute angle of link 2 from the upward vertical";
  Real p3(unit = "rad") "Absolute angle of link 3 from the upward vertical";
  Real p4(unit = "rad") "Absolute angle of link 4 from the upward vertical";
  Real w2(unit = "rad/s") "Absolute angular rate of link 2";
  Real w3(unit = "rad/s") "Absolute angular rate of link 3";
  Real w4(unit = "rad/s") "Absolute angular rate of link 4";
  Real a2(unit = "rad/s2") "Absolute angular acceleration of link 2";
  Real a3(unit = "rad/s2") "Absolute angular acceleration of link 3";
  Real a4(unit = "rad/s2") "Absolute angular acceleration of link 4";
  Real S(unit = "m") "Horizontal reach of the pen tip";
  Real rc2(unit = "m") "Horizontal reach of the centre of mass of link 2";
  Real rc3(unit = "m") "Horizontal reach of the centre of mass of link 3";
  Real rc4(unit = "m") "Horizontal reach of the centre of mass of link 4";
  Real H11(unit = "kg.m2") "Inertia about the vertical axis of joint 1, entry H11 of H(q)";
  Real D2(unit = "kg.m2/rad") "Partial derivative of H11 with respect to p2";
  Real D3(unit = "kg.m2/rad") "Partial derivative of H11 with respect to p3";
  Real D4(unit = "kg.m2/rad") "Partial derivative of H11 with respect to p4";
  Real J2(unit = "m/rad") "Partial derivative of z with respect to p2";
  Real J3(unit = "m/rad") "Partial derivative of z with respect to p3";
  Real J4(unit = "m/rad") "Partial derivative of z with respect to p4";
  Real tau1(unit = "N.m") "Net torque at joint 1 (input minus joint damping)";
  Real tau2(unit = "N.m") "Net torque at joint 2 (input minus joint damping)";
  Real tau3(unit = "N.m") "Net torque at joint 3 (input minus joint damping)";
  Real tau4(unit = "N.m") "Net torque at joint 4 (input minus joint damping)";
  Real zdd(unit = "m/s2") "Second time derivative of the constraint";

protected
  parameter Real mu22(unit = "kg.m2") = m2 * (l2 / 2) ^ 2 + (m3 + m4) * l2 ^ 2 + It2 "Planar inertia coefficient";
  parameter Real mu33(unit = "kg.m2") = m3 * (l3 / 2) ^ 2 + m4 * l3 ^ 2 + It3 "Planar inertia coefficient";
  parameter Real mu44(unit = "kg.m2") = m4 * (l4 / 2) ^ 2 + It4 "Planar inertia coefficient";
  parameter Real mu23(unit = "kg.m2") = (m3 * l3 / 2 + m4 * l3) * l2 "Planar inertia coefficient";
  parameter Real mu24(unit = "kg.m2") = m4 * l4 / 2 * l2 "Planar inertia coefficient";
  parameter Real mu34(unit = "kg.m2") = m4 * l4 / 2 * l3 "Planar inertia coefficient";
  parameter Real theta1(unit = "kg.m") = m2 * l2 / 2 + (m3 + m4) * l2 "Gravity parameter Theta_1 (eq 34)";
  parameter Real theta2(unit = "kg.m") = m3 * l3 / 2 + m4 * l3 "Gravity parameter Theta_2 (eq 34)";
  parameter Real theta3(unit = "kg.m") = m4 * l4 / 2 "Gravity parameter Theta_3 (eq 34)";

equation
  // kinematics: absolute pitch angles of links 2..4 measured from the upward vertical
  p2 = q[2];
  p3 = q[2] + q[3];
  p4 = q[2] + q[3] + q[4];
  w2 = qd[2];
  w3 = qd[2] + qd[3];
  w4 = qd[2] + qd[3] + qd[4];
  a2 = der(qd[2]);
  a3 = der(qd[2]) + der(qd[3]);
  a4 = der(qd[2]) + der(qd[3]) + der(qd[4]);
  for i in 1:4 loop
    der(q[i]) = qd[i];
  end for;

  // pen tip (eq 3)
  S = l2 * sin(p2) + l3 * sin(p3) + l4 * sin(p4);
  x = S * sin(q[1]);
  y = -S * cos(q[1]);
  z = l1 + l2 * cos(p2) + l3 * cos(p3) + l4 * cos(p4);
  J2 = -l2 * sin(p2);
  J3 = -l3 * sin(p3);
  J4 = -l4 * sin(p4);
  phid = J2 * w2 + J3 * w3 + J4 * w4;

  // inertia about the vertical axis
  rc2 = l2 / 2 * sin(p2);
  rc3 = l2 * sin(p2) + l3 / 2 * sin(p3);
  rc4 = l2 * sin(p2) + l3 * sin(p3) + l4 / 2 * sin(p4);
  H11 = Ia1 + m2 * rc2 ^ 2 + m3 * rc3 ^ 2 + m4 * rc4 ^ 2
        + Ia2 * cos(p2) ^ 2 + It2 * sin(p2) ^ 2
        + Ia3 * cos(p3) ^ 2 + It3 * sin(p3) ^ 2
        + Ia4 * cos(p4) ^ 2 + It4 * sin(p4) ^ 2;
  D2 = 2 * (m2 * rc2 * l2 / 2 + m3 * rc3 * l2 + m4 * rc4 * l2) * cos(p2) + 2 * (It2 - Ia2) * sin(p2) * cos(p2);
  D3 = 2 * (m3 * rc3 * l3 / 2 + m4 * rc4 * l3) * cos(p3) + 2 * (It3 - Ia3) * sin(p3) * cos(p3);
  D4 = 2 * m4 * rc4 * l4 / 2 * cos(p4) + 2 * (It4 - Ia4) * sin(p4) * cos(p4);

  // joint torques after the actuator damping C0
  tau1 = u[1] - C0_1 * qd[1];
  tau2 = u[2] - C0_2 * qd[2];
  tau3 = u[3] - C0_3 * qd[3];
  tau4 = u[4] - C0_4 * qd[4];

  // Lagrange's equations (eq 1), joint 1 and the pitch links in absolute angles
  H11 * der(qd[1]) + (D2 * w2 + D3 * w3 + D4 * w4) * qd[1] = tau1;
  mu22 * a2 + mu23 * (cos(p2 - p3) * a3 + sin(p2 - p3) * w3 ^ 2) + mu24 * (cos(p2 - p4) * a4 + sin(p2 - p4) * w4 ^ 2)
    - 0.5 * D2 * qd[1] ^ 2 - g0 * theta1 * sin(p2) = tau2 - tau3 + lambda * J2;
  mu33 * a3 + mu23 * (cos(p3 - p2) * a2 + sin(p3 - p2) * w2 ^ 2) + mu34 * (cos(p3 - p4) * a4 + sin(p3 - p4) * w4 ^ 2)
    - 0.5 * D3 * qd[1] ^ 2 - g0 * theta2 * sin(p3) = tau3 - tau4 + lambda * J3;
  mu44 * a4 + mu24 * (cos(p4 - p2) * a2 + sin(p4 - p2) * w2 ^ 2) + mu34 * (cos(p4 - p3) * a3 + sin(p4 - p3) * w3 ^ 2)
    - 0.5 * D4 * qd[1] ^ 2 - g0 * theta3 * sin(p4) = tau4 + lambda * J4;

  // Baumgarte stabilisation of the constraint z = 0 (eq 31)
  zdd = J2 * a2 + J3 * a3 + J4 * a4 - l2 * cos(p2) * w2 ^ 2 - l3 * cos(p3) * w3 ^ 2 - l4 * cos(p4) * w4 ^ 2;
  zdd + gamma_f * phid + gamma_f ^ 2 / 4 * z = 0;

  // power flows: d(Ekin + Epot)/dt = qd'u - qd'C0 qd + lambda dphi/dt
  der(W_in) = qd[1] * u[1] + qd[2] * u[2] + qd[3] * u[3] + qd[4] * u[4];
  der(W_damp) = C0_1 * qd[1] ^ 2 + C0_2 * qd[2] ^ 2 + C0_3 * qd[3] ^ 2 + C0_4 * qd[4] ^ 2;
  der(W_lambda) = lambda * phid;
  for i in 1:4 loop
    der(qd2int[i]) = qd[i] ^ 2;
  end for;

  // energies
  Ekin = 0.5 * H11 * qd[1] ^ 2 + 0.5 * (mu22 * w2 ^ 2 + mu33 * w3 ^ 2 + mu44 * w4 ^ 2)
         + mu23 * cos(p2 - p3) * w2 * w3 + mu24 * cos(p2 - p4) * w2 * w4 + mu34 * cos(p3 - p4) * w3 * w4;
  Epot = g0 * (m1 * l1 / 2 + (m2 + m3 + m4) * l1 + theta1 * cos(p2) + theta2 * cos(p3) + theta3 * cos(p4));

  annotation(
    experiment(StartTime = 0, StopTime = 5, Tolerance = 1e-8, Interval = 1e-3),
    Documentation(info = "<html><p>Pen tip: x = S sin q1, y = -S cos q1, z = l1 + sum l_i cos p_i with
S = sum l_i sin p_i and p2 = q2, p3 = q2 + q3, p4 = q2 + q3 + q4 (eq 3).
Dynamics: H(q) q'' + (1/2 H' + S) q' + C0 q' + g(q) - J_phi' lambda = u (eq 1), written for the
pitch links in absolute angles. The constraint z = 0 is enforced by Baumgarte's method,
z'' + gamma_f z' + gamma_f^2/4 z = 0 (eq 31), which makes q'' and lambda the solution of one linear system.</p></html>"));
end HandwritingRobot;
