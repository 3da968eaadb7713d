within ContourArm.Components;
block ServoAxis "One joint servo: position loop Kp, velocity loop Kv, torque constant Kt, torque limit (eq. 3)"
  parameter Types.PositionGain Kp(min=0) = 25 "Position loop gain Kp (> 0)";
  parameter Types.VelocityGain Kv(min=0) = 150 "Velocity loop gain Kv (> 0)";
  parameter Types.TorqueConstant Kt(min=0) = 0.104 "Torque constant Kt (> 0)";
  parameter Types.Torque tau_max(min=0) = 2.0 "Motor torque limit, |tau| <= tau_max (> 0)";
  input Types.Angle u "Joint position command";
  input Types.Angle q "Measured joint angle";
  input Types.AngularVelocity qd "Measured joint angular velocity";
  output Types.Torque tau "Motor torque after saturation";
  Types.Torque tau_demand "Torque the servo loops ask for, before saturation";
equation
  tau_demand = Kt*Kv*(Kp*(u - q) - qd);
  tau = if tau_demand > tau_max then tau_max elseif tau_demand < -tau_max then -tau_max else tau_demand;
end ServoAxis;
