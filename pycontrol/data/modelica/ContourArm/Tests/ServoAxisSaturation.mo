within ContourArm.Tests;
model ServoAxisSaturation "One servo axis driving a rigid inertia: a large step saturates the torque, overshoots under the limit and settles"
  parameter Types.Inertia J(min=0) = 0.3 "Driven inertia (> 0)";
  parameter Types.Angle u_step = 0.5 "Command step height";
  parameter Types.Time t_step = 0.1 "Step time";
  Components.ServoAxis axis(Kp=25, Kv=150, Kt=0.104, tau_max=2.0) "Servo under test";
  Types.Angle phi(start=0, fixed=true) "Angle of the inertia";
  Types.AngularVelocity w(start=0, fixed=true) "Angular velocity of the inertia";
equation
  axis.u = if time < t_step then 0 else u_step;
  axis.q = phi;
  axis.qd = w;
  der(phi) = w;
  J*der(w) = axis.tau;
  annotation(experiment(StartTime=0, StopTime=2.5, Tolerance=1e-8, Interval=0.001));
end ServoAxisSaturation;
