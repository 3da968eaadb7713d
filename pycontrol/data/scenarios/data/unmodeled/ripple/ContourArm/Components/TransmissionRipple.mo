within ContourArm.Components;
block TransmissionRipple "Torque ripple of a joint's transmission, periodic in the joint angle: amplitude*sin(periods*q + phase)"
  parameter Types.Torque amplitude(min=0) = 0.02 "Ripple amplitude at the joint";
  parameter Real periods(min=0) = 16 "Ripple periods per revolution of the joint";
  parameter Types.Angle phase = 0 "Phase of the ripple at q = 0";
  input Types.Angle q "Joint angle";
  output Types.Torque tau_r "Ripple torque the transmission takes from the motor torque before it reaches the link";
equation
  tau_r = amplitude*sin(periods*q + phase);
end TransmissionRipple;
