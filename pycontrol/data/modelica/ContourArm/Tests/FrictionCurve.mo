within ContourArm.Tests;
model FrictionCurve "Friction torque over a velocity sweep from -v_max to v_max, with a Stribeck excess"
  parameter Types.AngularVelocity v_max = 0.05 "Sweep amplitude";
  Components.Friction friction(D=8.0, mu=0.32, mu_s=0.1, v_stribeck=0.01, v_reg=1e-3) "Friction under test";
  Types.Angle phi(start=0, fixed=true) "Angle swept (integral of the velocity)";
equation
  friction.qd = v_max*(2*time - 1);
  der(phi) = friction.qd;
  annotation(experiment(StartTime=0, StopTime=1, Tolerance=1e-8, Interval=0.001));
end FrictionCurve;
