within ContourArm.Components;
block Friction "Viscous + Coulomb friction D*qd + mu*sgn(qd) (eqs. 5-6), sign regularized, optional Stribeck excess, the dry friction varying with the joint angle"
  parameter Types.RotationalDampingConstant D(min=0) = 0.008 "Viscous friction coefficient D";
  parameter Types.Torque mu(min=0) = 0.0008 "Coulomb friction level mu (its mean over the joint angle)";
  parameter Types.Torque mu_s(min=0) = 0 "Stribeck excess: static friction is mu + mu_s at rest (0 in the paper's model)";
  parameter Types.AngularVelocity v_stribeck(min=0) = 0.01 "Stribeck velocity, where the excess has decayed to 1/e (> 0)";
  parameter Types.AngularVelocity v_reg(min=0) = 1e-3 "Coulomb regularization: sgn(qd) is replaced by tanh(qd/v_reg) (> 0)";
  parameter Real variation(min=0, max=1) = 0.1 "Relative variation of the dry friction (Coulomb and Stribeck) with the joint angle";
  parameter Real periods(min=0) = 8 "Periods of the variation per revolution of the joint";
  parameter Types.Angle phase = 0 "Phase of the variation at q = 0";
  input Types.Angle q "Joint angle";
  input Types.AngularVelocity qd "Joint angular velocity";
  output Types.Torque tau_f "Friction torque opposing the motion";
equation
  tau_f = D*qd + (1 + variation*cos(periods*q + phase))*(mu + mu_s*exp(-(qd/v_stribeck)^2))*tanh(qd/v_reg);
end Friction;
