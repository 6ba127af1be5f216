model Dahlquist "Dahlquist's test equation der(x) = lam * x, for the order and stability of the runtime's integrator"
  parameter Real lam(unit = "1/s") = -1000 "Eigenvalue";
  output Real x(start = 1, fixed = true) "State";
equation
  der(x) = lam * x;
end Dahlquist;
