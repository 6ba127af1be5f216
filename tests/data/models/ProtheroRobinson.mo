model ProtheroRobinson "Prothero-Robinson: der(y) = L (y - g) + der(g), g = sin(omega time); y = g from y(0) = 0"
  parameter Real L(unit = "1/s") = -1e6 "Stiffness (negative)";
  parameter Real omega(unit = "rad/s") = 1000 "Angular frequency of the smooth solution";
  output Real y(start = 0, fixed = true) "State";
equation
  der(y) = L * (y - sin(omega * time)) + omega * cos(omega * time);
end ProtheroRobinson;
