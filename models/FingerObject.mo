model FingerObject
  "Planar 3-joint finger turning an object pivoted at O_m through a rolling contact (Arimoto, Hashiguchi, Bae, Section 3, eqs 14-23)"

  // ---- finger links = Table 1 links 2..4 (uniform rods, centre of mass at mid-length) ----
  parameter Real l1(unit = "m") = 0.080 "Length of finger link 1";
  parameter Real l2(unit = "m") = 0.050 "Length of finger link 2";
  parameter Real l3(unit = "m") = 0.030 "Length of finger link 3 (up to the centre O0 of the tip hemisphere)";
  parameter Real m1(unit = "kg") = 64.24e-3 "Mass of finger link 1";
  parameter Real m2(unit = "kg") = 40.15e-3 "Mass of finger link 2";
  parameter Real m3(unit = "kg") = 24.09e-3 "Mass of finger link 3";
  parameter Real I1(unit = "kg.m2") = 3.480e-5 "Moment of inertia of finger link 1 about its centre of mass";
  parameter Real I2(unit = "kg.m2") = 0.870e-5 "Moment of inertia of finger link 2 about its centre of mass";
  parameter Real I3(unit = "kg.m2") = 0.201e-5 "Moment of inertia of finger link 3 about its centre of mass";
  parameter Real C0_1(unit = "N.m.s/rad") = 0 "Viscous damping of finger joint 1";
  parameter Real C0_2(unit = "N.m.s/rad") = 0 "Viscous damping of finger joint 2";
  parameter Real C0_3(unit = "N.m.s/rad") = 0 "Viscous damping of finger joint 3";
  // ---- tip and object (CONVENTIONS.md) ----
  parameter Real r(unit = "m") = 0.010 "Radius of the finger-tip hemisphere";
  parameter Real l(unit = "m") = 0.020 "Distance from the pivot O_m to the flat contact surface of the object";
  parameter Real xm(unit = "m") = 0.070 "Pivot O_m of the object, x";
  parameter Real ym(unit = "m") = 0.110 "Pivot O_m of the object, y";
  parameter Real I(unit = "kg.m2") = 1.3333e-5 "Moment of inertia of the object about O_m";
  parameter Real c0(unit = "m") = -0.02070796326794897 "Integration constant of the rolling constraint R = c0 + Y + r phi (eq 18); must make R = 0 at the initial state (default: the default start values)";
  parameter Real gamma_f(unit = "1/s") = 1000 "Baumgarte coefficient of the contact and rolling constraints";

  // ---- inputs ----
  input Real u[3](each unit = "N.m") "Joint torques";

  // ---- states (start: CONVENTIONS.md, tip on the surface at Y = 0.005 m, psi3 = pi/2) ----
  output Real q[3](each unit = "rad", start = {-0.28244608, 0.98468568, 0.86855672}, each fixed = true) "Finger joint angles";
  output Real qd[3](each unit = "rad/s", start = {0, 0, 0}, each fixed = true) "Finger joint angular velocities";
  output Real theta(unit = "rad", start = 0, fixed = true) "Rotation angle of the object about O_m";
  output Real thetad(unit = "rad/s", start = 0, fixed = true) "Angular velocity of the object";

  // ---- power flows, integrated as states from t = 0 (the energy balance of any input) ----
  output Real W_in(unit = "J", start = 0, fixed = true) "Work of the joint torques u since t = 0, integral of qd'u dt";
  output Real W_damp(unit = "J", start = 0, fixed = true) "Energy taken out by the joint damping C0 since t = 0, integral of qd'C0 qd dt";
  output Real W_f(unit = "J", start = 0, fixed = true) "Work of the normal contact force since t = 0, integral of f dQ/dt dt";
  output Real W_lambda(unit = "J", start = 0, fixed = true) "Work of the tangential contact force since t = 0, integral of lambda dR/dt dt";
  output Real qd2int[3](each unit = "rad2/s", start = {0, 0, 0}, each fixed = true) "Integral of qd_i^2 dt since t = 0 (the dissipation of a diagonal damping law c I is c sum qd2int)";

  // ---- outputs ----
  output Real x0(unit = "m") "Centre O0 of the tip hemisphere, x";
  output Real y0(unit = "m") "Centre O0 of the tip hemisphere, y";
  output Real Y(unit = "m") "Position of the contact along the object surface, (O0 - O_m).t (eq 17)";
  output Real phi(unit = "rad") "Angle phi = pi + theta - q1 - q2 - q3 (eq 17)";
  output Real Q(unit = "m") "Contact constraint Q = -(r + l) + (O_m - O0).n (eq 15)";
  output Real R(unit = "m") "Rolling constraint R = c0 + Y + r phi (eq 18)";
  output Real Qd(unit = "m/s") "Time derivative of Q";
  output Real Rd(unit = "m/s") "Time derivative of R";
  output Real x0d(unit = "m/s") "Velocity of O0, x";
  output Real y0d(unit = "m/s") "Velocity of O0, y";
  output Real f(unit = "N") "Normal contact force, > 0 when the finger pushes on the object (eq 19)";
  output Real lambda(unit = "N") "Tangential contact force, the multiplier of the rolling constraint (eq 19)";
  output Real Ekin(unit = "J") "Kinetic energy of finger and object, eq (14)";

  // ---- internal variables ----
  Real psi1(unit = "rad") "Absolute angle of link 1 from +y towards +x";
  Real psi2(unit = "rad") "Absolute angle of link 2 from +y towards +x";
  Real psi3(unit = "rad") "Absolute angle of link 3 from +y towards +x";
  Real w1(unit = "rad/s") "Absolute angular rate of link 1";
  Real w2(unit = "rad/s") "Absolute angular rate of link 2";
  Real w3(unit = "rad/s") "Absolute angular rate of link 3";
  Real a1(unit = "rad/s2") "Absolute angular acceleration of link 1";
  Real a2(unit = "rad/s2") "Absolute angular acceleration of link 2";
  Real a3(unit = "rad/s2") "Absolute angular acceleration of link 3";
  Real x0dd(unit = "m/s2") "Acceleration of O0, x";
  Real y0dd(unit = "m/s2") "Acceleration of O0, y";
  Real nx(unit = "1") "Contact normal into the object, x";
  Real ny(unit = "1") "Contact normal into the object, y";
  Real tx(unit = "1") "Tangent of the object surface, x";
  Real ty(unit = "1") "Tangent of the object surface, y";
  Real Dn(unit = "m") "(O_m - O0).n";
  Real Dt(unit = "m") "(O_m - O0).t";
  Real GQ1(unit = "m/rad") "Partial derivative of Q with respect to psi1";
  Real GQ2(unit = "m/rad") "Partial derivative of Q with respect to psi2";
  Real GQ3(unit = "m/rad") "Partial derivative of Q with respect to psi3";
  Real GR1(unit = "m/rad") "Partial derivative of R with respect to psi1";
  Real GR2(unit = "m/rad") "Partial derivative of R with respect to psi2";
  Real GR3(unit = "m/rad") "Partial derivative of R with respect to psi3";
  Real tau1(unit = "N.m") "Net torque at joint 1 (input minus joint damping)";
  Real tau2(unit = "N.m") "Net torque at joint 2 (input minus joint damping)";
  Real tau3(unit = "N.m") "Net torque at joint 3 (input minus joint damping)";
  Real Qdd(unit = "m/s2") "Second time derivative of Q";
  Real Rdd(unit = "m/s2") "Second time derivative of R";

protected
  parameter Real mu11(unit = "kg.m2") = m1 * (l1 / 2) ^ 2 + I1 + (m2 + m3) * l1 ^ 2 "Planar inertia coefficient";
  parameter Real mu22(unit = "kg.m2") = m2 * (l2 / 2) ^ 2 + I2 + m3 * l2 ^ 2 "Planar inertia coefficient";
  parameter Real mu33(unit = "kg.m2") = m3 * (l3 / 2) ^ 2 + I3 "Planar inertia coefficient";
  parameter Real mu12(unit = "kg.m2") = (m2 * l2 / 2 + m3 * l2) * l1 "Planar inertia coefficient";
  parameter Real mu13(unit = "kg.m2") = m3 * l3 / 2 * l1 "Planar inertia coefficient";
  parameter Real mu23(unit = "kg.m2") = m3 * l3 / 2 * l2 "Planar inertia coefficient";

equation
  // kinematics in absolute link angles psi_i = q1 + ... + qi
  psi1 = q[1];
  psi2 = q[1] + q[2];
  psi3 = q[1] + q[2] + q[3];
  w1 = qd[1];
  w2 = qd[1] + qd[2];
  w3 = qd[1] + qd[2] + qd[3];
  a1 = der(qd[1]);
  a2 = der(qd[1]) + der(qd[2]);
  a3 = der(qd[1]) + der(qd[2]) + der(qd[3]);
  for i in 1:3 loop
    der(q[i]) = qd[i];
  end for;
  der(theta) = thetad;

  // centre of the tip hemisphere O0 and its derivatives
  x0 = l1 * sin(psi1) + l2 * sin(psi2) + l3 * sin(psi3);
  y0 = l1 * cos(psi1) + l2 * cos(psi2) + l3 * cos(psi3);
  x0d = l1 * cos(psi1) * w1 + l2 * cos(psi2) * w2 + l3 * cos(psi3) * w3;
  y0d = -l1 * sin(psi1) * w1 - l2 * sin(psi2) * w2 - l3 * sin(psi3) * w3;
  x0dd = l1 * (cos(psi1) * a1 - sin(psi1) * w1 ^ 2) + l2 * (cos(psi2) * a2 - sin(psi2) * w2 ^ 2)
         + l3 * (cos(psi3) * a3 - sin(psi3) * w3 ^ 2);
  y0dd = -l1 * (sin(psi1) * a1 + cos(psi1) * w1 ^ 2) - l2 * (sin(psi2) * a2 + cos(psi2) * w2 ^ 2)
         - l3 * (sin(psi3) * a3 + cos(psi3) * w3 ^ 2);

  // contact frame of the object surface
  nx = cos(theta);
  ny = -sin(theta);
  tx = sin(theta);
  ty = cos(theta);
  Dn = (xm - x0) * nx + (ym - y0) * ny;
  Dt = (xm - x0) * tx + (ym - y0) * ty;

  // constraints (eqs 15, 17, 18) and their time derivatives
  Q = -(r + l) + Dn;
  Y = -Dt;
  phi = 3.141592653589793 + theta - psi3;
  R = c0 + Y + r * phi;
  Qd = -(x0d * nx + y0d * ny) - thetad * Dt;
  Rd = (x0d * tx + y0d * ty) - thetad * Dn + r * (thetad - w3);
  Qdd = -(x0dd * nx + y0dd * ny) + 2 * thetad * (x0d * tx + y0d * ty) - der(thetad) * Dt - thetad ^ 2 * Dn;
  Rdd = (x0dd * tx + y0dd * ty) + 2 * thetad * (x0d * nx + y0d * ny) - der(thetad) * Dn + thetad ^ 2 * Dt
        + r * (der(thetad) - a3);

  // gradients of Q and R with respect to the absolute link angles (eq 22)
  GQ1 = -l1 * (cos(psi1) * nx - sin(psi1) * ny);
  GQ2 = -l2 * (cos(psi2) * nx - sin(psi2) * ny);
  GQ3 = -l3 * (cos(psi3) * nx - sin(psi3) * ny);
  GR1 = l1 * (cos(psi1) * tx - sin(psi1) * ty);
  GR2 = l2 * (cos(psi2) * tx - sin(psi2) * ty);
  GR3 = l3 * (cos(psi3) * tx - sin(psi3) * ty) - r;

  // joint torques after the joint damping
  tau1 = u[1] - C0_1 * qd[1];
  tau2 = u[2] - C0_2 * qd[2];
  tau3 = u[3] - C0_3 * qd[3];

  // Lagrange's equations of the finger (eq 20) in absolute angles: the torque on link i is tau_i - tau_(i+1)
  mu11 * a1 + mu12 * (cos(psi1 - psi2) * a2 + sin(psi1 - psi2) * w2 ^ 2) + mu13 * (cos(psi1 - psi3) * a3 + sin(psi1 - psi3) * w3 ^ 2)
    = tau1 - tau2 + GQ1 * f + GR1 * lambda;
  mu22 * a2 + mu12 * (cos(psi2 - psi1) * a1 + sin(psi2 - psi1) * w1 ^ 2) + mu23 * (cos(psi2 - psi3) * a3 + sin(psi2 - psi3) * w3 ^ 2)
    = tau2 - tau3 + GQ2 * f + GR2 * lambda;
  mu33 * a3 + mu13 * (cos(psi3 - psi1) * a1 + sin(psi3 - psi1) * w1 ^ 2) + mu23 * (cos(psi3 - psi2) * a2 + sin(psi3 - psi2) * w2 ^ 2)
    = tau3 + GQ3 * f + GR3 * lambda;
  // the object (eq 21): dQ/dtheta = -Dt = Y, dR/dtheta = -Dn + r (= -l on Q = 0, eq 22)
  I * der(thetad) = -Dt * f + (r - Dn) * lambda;

  // Baumgarte stabilisation of both constraints
  Qdd + gamma_f * Qd + gamma_f ^ 2 / 4 * Q = 0;
  Rdd + gamma_f * Rd + gamma_f ^ 2 / 4 * R = 0;

  // power flows: dEkin/dt = qd'u - qd'C0 qd + f dQ/dt + lambda dR/dt (no gravity)
  der(W_in) = qd[1] * u[1] + qd[2] * u[2] + qd[3] * u[3];
  der(W_damp) = C0_1 * qd[1] ^ 2 + C0_2 * qd[2] ^ 2 + C0_3 * qd[3] ^ 2;
  der(W_f) = f * Qd;
  der(W_lambda) = lambda * Rd;
  for i in 1:3 loop
    der(qd2int[i]) = qd[i] ^ 2;
  end for;

  // kinetic energy (eq 14)
  Ekin = 0.5 * (mu11 * w1 ^ 2 + mu22 * w2 ^ 2 + mu33 * w3 ^ 2) + mu12 * cos(psi1 - psi2) * w1 * w2
         + mu13 * cos(psi1 - psi3) * w1 * w3 + mu23 * cos(psi2 - psi3) * w2 * w3 + 0.5 * I * thetad ^ 2;

  annotation(
    experiment(StartTime = 0, StopTime = 30, Tolerance = 1e-8, Interval = 1e-3),
    Documentation(info = "<html><p>Planar, no gravity. Link i points along (sin psi_i, cos psi_i), psi_i = q1 + ... + qi;
O0 = sum l_i (sin psi_i, cos psi_i). Contact normal into the object n = (cos theta, -sin theta), tangent
t = (sin theta, cos theta). Q = -(r + l) + (O_m - O0).n (eq 15), Y = (O0 - O_m).t, phi = pi + theta - sum q
(eq 17), R = c0 + Y + r phi (eq 18). H(q) q'' + (1/2 H' + S) q' = u + (dQ/dq)' f + (dR/dq)' lambda (eq 20),
I theta'' = (dQ/dtheta) f + (dR/dtheta) lambda (eq 21); both constraints by Baumgarte,
Q'' + gamma_f Q' + gamma_f^2/4 Q = 0 and the same for R. Set c0 = -(Y + r phi) of the initial state.</p></html>"));
end FingerObject;
