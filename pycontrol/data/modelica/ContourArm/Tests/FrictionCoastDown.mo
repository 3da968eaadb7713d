within ContourArm.Tests;
model FrictionCoastDown "A flywheel coasting down under viscous + Coulomb friction: w(t) = (w0 + mu/D) exp(-D t/J) - mu/D while w >> v_reg"
  parameter Types.Inertia J(min=0) = 0.01 "Flywheel inertia (> 0)";
  parameter Types.AngularVelocity w0 = 1.0 "Initial angular velocity";
  Components.Friction friction(D=0.05, mu=0.02, mu_s=0, v_stribeck=0.01, v_reg=1e-3) "Friction under test";
  Types.AngularVelocity w(start=w0, fixed=true) "Flywheel angular velocity";
equation
  friction.qd = w;
  J*der(w) = -friction.tau_f;
  annotation(experiment(StartTime=0, StopTime=0.5, Tolerance=1e-8, Interval=0.001));
end FrictionCoastDown;
