model PlanarReach
  "3-joint planar arm in the vertical x-y plane (y up, gravity along -y): a redundant reaching task, written for the bench's plug-in example"

  // ---- links: uniform rods, centre of mass at mid-length, inertia m l^2/12 about it ----
  parameter Real l1(unit = "m") = 0.30 "Length of link 1";
  parameter Real l2(unit = "m") = 0.25 "Length of link 2";
  parameter Real l3(unit = "m") = 0.15 "Length of link 3";
  parameter Real m1(unit = "kg") = 1.2 "Mass of link 1";
  parameter Real m2(unit = "kg") = 0.9 "Mass of link 2";
  parameter Real m3(unit = "kg") = 0.4 "Mass of link 3";
  parameter Real g0(unit = "m/s2") = 9.81 "Gravitational acceleration, along -y";

  // ---- inputs ----
  input Real u[3](each unit = "N.m") "Joint torques";

  // ---- states: relative joint angles, q1 measured from +x ----
  output Real q[3](each unit = "rad", start = {1.2, -0.9, -0.6}, each fixed = true) "Relative joint angles";
  output Real qd[3](each unit = "rad/s", start = {0, 0, 0}, each fixed = true) "Joint angular velocities";

  // ---- outputs ----
  output Real x(unit = "m") "Tip position x";
  output Real y(unit = "m") "Tip position y";
  output Real Ekin(unit = "J") "Kinetic energy 1/2 qd' H(q) qd";
  output Real Epot(unit = "J") "Potential energy of gravity (zero at y = 0)";
  output Real W_in(unit = "J", start = 0, fixed = true) "Work of the joint torques since t = 0, integral of qd'u dt";
  output Real qd2int[3](each unit = "rad2/s", start = {0, 0, 0}, each fixed = true) "Integral of qd_i^2 dt since t = 0";

  // ---- internal variables ----
  Real th1(unit = "rad") "Absolute angle of link 1 from +x";
  Real th2(unit = "rad") "Absolute angle of link 2 from +x";
  Real th3(unit = "rad") "Absolute angle of link 3 from +x";
  Real w1(unit = "rad/s") "Absolute angular rate of link 1";
  Real w2(unit = "rad/s") "Absolute angular rate of link 2";
  Real w3(unit = "rad/s") "Absolute angular rate of link 3";
  Real a1(unit = "rad/s2") "Absolute angular acceleration of link 1";
  Real a2(unit = "rad/s2") "Absolute angular acceleration of link 2";
  Real a3(unit = "rad/s2") "Absolute angular acceleration of link 3";
  Real tau1(unit = "N.m") "Generalised force on the absolute angle of link 1";
  Real tau2(unit = "N.m") "Generalised force on the absolute angle of link 2";
  Real tau3(unit = "N.m") "Generalised force on the absolute angle of link 3";

protected
  parameter Real M11(unit = "kg.m2") = m1 * l1 ^ 2 / 12 + m1 * (l1 / 2) ^ 2 + (m2 + m3) * l1 ^ 2 "Inertia coefficient of link 1";
  parameter Real M22(unit = "kg.m2") = m2 * l2 ^ 2 / 12 + m2 * (l2 / 2) ^ 2 + m3 * l2 ^ 2 "Inertia coefficient of link 2";
  parameter Real M33(unit = "kg.m2") = m3 * l3 ^ 2 / 12 + m3 * (l3 / 2) ^ 2 "Inertia coefficient of link 3";
  parameter Real M12(unit = "kg.m2") = (m2 * l2 / 2 + m3 * l2) * l1 "Coupling coefficient of links 1 and 2";
  parameter Real M13(unit = "kg.m2") = m3 * l3 / 2 * l1 "Coupling coefficient of links 1 and 3";
  parameter Real M23(unit = "kg.m2") = m3 * l3 / 2 * l2 "Coupling coefficient of links 2 and 3";
  parameter Real G1(unit = "N.m") = (m1 * l1 / 2 + (m2 + m3) * l1) * g0 "Gravity coefficient of link 1";
  parameter Real G2(unit = "N.m") = (m2 * l2 / 2 + m3 * l2) * g0 "Gravity coefficient of link 2";
  parameter Real G3(unit = "N.m") = m3 * l3 / 2 * g0 "Gravity coefficient of link 3";

equation
  // absolute link angles th_i = q1 + ... + qi
  th1 = q[1];
  th2 = q[1] + q[2];
  th3 = q[1] + q[2] + q[3];
  w1 = qd[1];
  w2 = qd[1] + qd[2];
  w3 = qd[1] + qd[2] + qd[3];
  a1 = der(qd[1]);
  a2 = der(qd[1]) + der(qd[2]);
  a3 = der(qd[1]) + der(qd[2]) + der(qd[3]);
  for i in 1:3 loop
    der(q[i]) = qd[i];
  end for;

  // joint torques as generalised forces on the absolute angles (the work u'qd = tau'w)
  tau1 = u[1] - u[2];
  tau2 = u[2] - u[3];
  tau3 = u[3];

  // Lagrange's equations in absolute angles: sum_j M_ij (cos(th_i - th_j) a_j + sin(th_i - th_j) w_j^2) + dP/dth_i = tau_i
  M11 * a1 + M12 * (cos(th1 - th2) * a2 + sin(th1 - th2) * w2 ^ 2) + M13 * (cos(th1 - th3) * a3 + sin(th1 - th3) * w3 ^ 2)
    + G1 * cos(th1) = tau1;
  M12 * (cos(th2 - th1) * a1 + sin(th2 - th1) * w1 ^ 2) + M22 * a2 + M23 * (cos(th2 - th3) * a3 + sin(th2 - th3) * w3 ^ 2)
    + G2 * cos(th2) = tau2;
  M13 * (cos(th3 - th1) * a1 + sin(th3 - th1) * w1 ^ 2) + M23 * (cos(th3 - th2) * a2 + sin(th3 - th2) * w2 ^ 2) + M33 * a3
    + G3 * cos(th3) = tau3;

  // tip and energies
  x = l1 * cos(th1) + l2 * cos(th2) + l3 * cos(th3);
  y = l1 * sin(th1) + l2 * sin(th2) + l3 * sin(th3);
  Ekin = 0.5 * (M11 * w1 ^ 2 + M22 * w2 ^ 2 + M33 * w3 ^ 2) + M12 * cos(th1 - th2) * w1 * w2
         + M13 * cos(th1 - th3) * w1 * w3 + M23 * cos(th2 - th3) * w2 * w3;
  Epot = G1 * sin(th1) + G2 * sin(th2) + G3 * sin(th3);
  // power flows: d(Ekin + Epot)/dt = qd'u (no damping, no constraint)
  der(W_in) = qd[1] * u[1] + qd[2] * u[2] + qd[3] * u[3];
  for i in 1:3 loop
    der(qd2int[i]) = qd[i] ^ 2;
  end for;

  annotation(experiment(StartTime = 0, StopTime = 10, Tolerance = 1e-8, Interval = 1e-3));
end PlanarReach;
