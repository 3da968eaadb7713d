within;
package ContourArm "The shipped ContourArm on a base tilted by alpha_tilt (default 3 mrad, 0.17 deg) towards phi_tilt: gravity torques that depend on both joint angles, up to 1.6 % of the default torque limit of joint 1 (docs/unmodeled.md)"
  annotation(Documentation(info="<html><p>
A copy of the shipped package (without its Tests) with one effect more: the arm's plane is
tilted from the horizontal by alpha_tilt, rising along the direction phi_tilt (from +x
towards +y), so gravity pulls the links' centres of gravity in the plane with
9.80665 m/s2*sin(alpha_tilt). The torques that hold the links (Components.TwoLinkMechanics, g1, g2)
are, with g = 9.80665 m/s2, phi = phi_tilt and the joint torques of the mechanics (the gear ratios enter
only the reflected motor inertia):
g1 = g*sin(alpha_tilt)*((m1*lg1 + m2*l1)*cos(q1 + phi) + m2*lg2*cos(q1 + q2 + phi)),
g2 = g*sin(alpha_tilt)*m2*lg2*cos(q1 + q2 + phi).
A base levelled by eye is off by a few mm per metre; 3 mrad gives at most 0.032 N.m on
joint 1 and 0.0068 N.m on joint 2. alpha_tilt = 0 gives the shipped arm.
</p></html>"));
end ContourArm;
