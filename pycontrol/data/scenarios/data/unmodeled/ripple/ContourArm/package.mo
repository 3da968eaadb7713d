within;
package ContourArm "The shipped ContourArm with a transmission torque ripple periodic in each joint's angle, A_rj*sin(n_rj*qj + phi_rj) (default 0.02 and 0.01 N.m, 1 % of the default torque limits, 16 periods per revolution): an effect the controllers' model lacks (docs/unmodeled.md)"
  annotation(Documentation(info="<html><p>
A copy of the shipped package (without its Tests) with one effect more: the joint's
transmission takes a ripple torque tau_r = A_r*sin(n_r*q + phi_r) from the motor torque
before it reaches the link (Components.TransmissionRipple, between each ServoAxis and the
mechanics in ServoArm). The outputs tau1, tau2 stay the motor torques. A real harmonic
drive ripples at 2 periods per wave-generator revolution, 2k = 320 per joint revolution
(0.02 rad), and motor cogging higher still: too fine for the learned controller's 40 units
per input over a training range of about 0.4 rad. The default, 16 periods per revolution
(0.39 rad), is a low-order ripple of the output stage (the output bearing's rollers, the
splines' pitch errors), about one period across the training region; n_r1, n_r2 set
another. A_r1, A_r2 = 0 give the shipped arm.
</p></html>"));
end ContourArm;
