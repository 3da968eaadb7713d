within ContourArm.Tests;
model ServoArmStep "The whole arm, paper's parameters: a small command step at t = 0.1 s that keeps the torques below their limits"
  ServoArm arm "Plant under test (the FMU boundary model)";
equation
  arm.u1 = if time < 0.1 then 0 else 0.003;
  arm.u2 = if time < 0.1 then 0 else -0.002;
  annotation(experiment(StartTime=0, StopTime=1, Tolerance=1e-8, Interval=0.001));
end ServoArmStep;
