within;
package ContourArm "The shipped ContourArm with a tool payload at the tip (m_tip): an example of your own arm (docs/own-arm.md)"
  annotation(Documentation(info="<html><p>
Plant model for high-precision contour control: two servo axes (position loop Kp,
velocity loop Kv, torque constant Kt, torque limit tau_max), viscous and Coulomb
friction (Coulomb sign regularized with v_fric), and the two-link mechanics with
the reflected motor inertia k^2*JM and the interference terms of eqs. 5-6, with
the paper's glitches corrected (see docs/paper-notes.md in the repository). SI units throughout.
</p></html>"));
end ContourArm;
