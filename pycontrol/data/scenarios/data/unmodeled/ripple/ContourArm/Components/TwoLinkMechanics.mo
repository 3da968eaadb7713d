within ContourArm.Components;
model TwoLinkMechanics "Two-link arm in the horizontal plane with reflected motor inertia and link interference (eqs. 3, 5, 6)"
  // Parameter names differ from ServoArm's on purpose: pymoca 0.12 resolves a
  // modifier k1=k1 inside the component's own scope (a self-reference).
  parameter Real ratio1(min=0) = 160 "Gear ratio of joint 1 (> 0)";
  parameter Real ratio2(min=0) = 161 "Gear ratio of joint 2 (> 0)";
  parameter Types.Inertia J_motor1(min=0) = 4.0e-7 "Motor inertia of joint 1";
  parameter Types.Inertia J_motor2(min=0) = 2.7e-7 "Motor inertia of joint 2";
  parameter Types.Mass mass1(min=0) = 2.86 "Mass of link 1 (> 0)";
  parameter Types.Mass mass2(min=0) = 2.19 "Mass of link 2 (> 0)";
  parameter Types.Length length1(min=0) = 0.25 "Length of link 1 (> 0)";
  parameter Types.Length length2(min=0) = 0.215 "Length of link 2 (> 0)";
  parameter Types.Length cog1(min=0) = 0.11 "Joint axis to centre of gravity, link 1";
  parameter Types.Length cog2(min=0) = 0.105 "Joint axis to centre of gravity, link 2";
  parameter Types.Angle q1_start = 0 "Initial angle of joint 1";
  parameter Types.Angle q2_start = 0 "Initial angle of joint 2";
  parameter Types.AngularVelocity qd1_start = 0 "Initial angular velocity of joint 1";
  parameter Types.AngularVelocity qd2_start = 0 "Initial angular velocity of joint 2";
  input Types.Torque tau1 "Motor torque at joint 1";
  input Types.Torque tau2 "Motor torque at joint 2";
  input Types.Torque tau_f1 "Friction torque at joint 1";
  input Types.Torque tau_f2 "Friction torque at joint 2";
  Types.Angle q1(start=0) "Joint 1 angle";
  Types.Angle q2(start=0) "Joint 2 angle";
  Types.AngularVelocity qd1(start=0) "Joint 1 angular velocity";
  Types.AngularVelocity qd2(start=0) "Joint 2 angular velocity";
  Types.AngularAcceleration qdd1 "Joint 1 angular acceleration";
  Types.AngularAcceleration qdd2 "Joint 2 angular acceleration";
  Types.Torque i1 "Interference torque on joint 1 (eq. 5)";
  Types.Torque i2 "Interference torque on joint 2 (eq. 6)";
protected
  parameter Types.Inertia M1 = ratio1^2*J_motor1 + mass1*cog1^2 + mass2*(length1^2 + cog2^2) + mass1*length1^2/3 + mass2*length2^2/3 "Own inertia of joint 1 (eq. 3)";
  parameter Types.Inertia M2 = ratio2^2*J_motor2 + mass2*cog2^2 + mass2*length2^2/3 "Own inertia of joint 2 (eq. 3)";
  parameter Types.Inertia a = mass2*length1*cog2 "Interference coefficient mass2*length1*cog2";
  parameter Types.Inertia b = mass2*cog2^2 + mass2*length2^2/3 "Interference coefficient mass2*(cog2^2 + length2^2/3)";
initial equation
  q1 = q1_start;
  q2 = q2_start;
  qd1 = qd1_start;
  qd2 = qd2_start;
equation
  der(q1) = qd1;
  der(q2) = qd2;
  der(qd1) = qdd1;
  der(qd2) = qdd2;
  i1 = 2*a*cos(q2)*qdd1 + (b + a*cos(q2))*qdd2 - 2*a*qd1*qd2*sin(q2) - a*qd2^2*sin(q2);
  i2 = (b + a*cos(q2))*qdd1 + a*qd1^2*sin(q2);
  M1*qdd1 + i1 + tau_f1 = tau1;
  M2*qdd2 + i2 + tau_f2 = tau2;
end TwoLinkMechanics;
