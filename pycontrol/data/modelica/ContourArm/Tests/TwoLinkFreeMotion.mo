within ContourArm.Tests;
model TwoLinkFreeMotion "The two-link mechanics alone, no motor torque and no friction: the kinetic energy 1/2 qd'M(q)qd stays constant"
  Components.TwoLinkMechanics arm(q2_start=0.3, qd1_start=1.0, qd2_start=-2.0) "Mechanics under test, paper's links";
equation
  arm.tau1 = 0;
  arm.tau2 = 0;
  arm.tau_f1 = 0;
  arm.tau_f2 = 0;
  annotation(experiment(StartTime=0, StopTime=2, Tolerance=1e-8, Interval=0.001));
end TwoLinkFreeMotion;
