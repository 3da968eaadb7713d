within ContourArm.Tests;
model ServoArmSine "The whole arm with big friction (D = 8, mu = 0.32): continuous sine commands"
  ServoArm arm(D1=8.0, D2=8.0, mu1=0.32, mu2=0.32) "Plant under test (the FMU boundary model)";
  constant Real pi = 3.14159265358979323846;
equation
  arm.u1 = 0.10*sin(2*pi*0.5*time);
  arm.u2 = 0.08*sin(2*pi*0.7*time + 0.3);
  annotation(experiment(StartTime=0, StopTime=2, Tolerance=1e-8, Interval=0.001));
end ServoArmSine;
