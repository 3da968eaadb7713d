within ContourArm.Components;
block Friction "Viscous + Coulomb friction D*qd + mu*sgn(qd) (eqs. 5-6), sign regularized, optional Stribeck excess"
  parameter Types.RotationalDampingConstant D(min=0) = 0.008 "Viscous friction coefficient D";
  parameter Types.Torque mu(min=0) = 0.0008 "Coulomb friction level mu";
  parameter Types.Torque mu_s(min=0) = 0 "Stribeck excess: static friction is mu + mu_s at rest (0 in the paper's model)";
  parameter Types.AngularVelocity v_stribeck(min=0) = 0.01 "Stribeck velocity, where the excess has decayed to 1/e (> 0)";
  parameter Types.AngularVelocity v_reg(min=0) = 1e-3 "Coulomb regularization: sgn(qd) is replaced by tanh(qd/v_reg) (> 0)";
  input Types.AngularVelocity qd "Joint angular velocity";
  output Types.Torque tau_f "Friction torque opposing the motion";
equation
  tau_f = D*qd + (mu + mu_s*exp(-(qd/v_stribeck)^2))*tanh(qd/v_reg);
end Friction;
