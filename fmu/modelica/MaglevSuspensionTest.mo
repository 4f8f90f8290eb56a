within;
model MaglevSuspensionTest
  "Open-loop excursion of MaglevSuspension: a coil-voltage pulse at constant mass on a level rail"

  parameter Real Vo(unit="V") = 100 "Equilibrium coil voltage (Io*Rc)";
  parameter Real dV(unit="V") = 4 "Height of the voltage pulse";
  parameter Real t_on(unit="s") = 0.05 "Pulse start, on the 1 ms communication grid";
  parameter Real t_off(unit="s") = 0.1 "Pulse end, on the 1 ms communication grid";
  parameter Real mass(unit="kg") = 1000 "Suspended mass, held constant";

  MaglevSuspension plant;

equation
  // Piecewise constant between grid points, so a zero-order-hold FMU master sees it exactly.
  plant.V_coil = if time >= t_on and time < t_off then Vo + dV else Vo;
  plant.zt_dot = 0;
  plant.M = mass;
end MaglevSuspensionTest;
