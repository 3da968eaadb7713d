within ContourArm.Tests;
model ServoArmSaturatingStep "The whole arm: a large command step at t = 0.1 s drives both motor torques into their limits"
  ServoArm arm "Plant under test (the FMU boundary model)";
equation
  arm.u1 = if time < 0.1 then 0 else 0.2;
  arm.u2 = if time < 0.1 then 0 else -0.2;
  annotation(experiment(StartTime=0, StopTime=1, Tolerance=1e-8, Interval=0.001));
end ServoArmSaturatingStep;
