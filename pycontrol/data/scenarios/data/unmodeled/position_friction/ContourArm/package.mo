within;
package ContourArm "The shipped ContourArm whose dry (Coulomb and Stribeck) friction varies with each joint's angle by the factor 1 + beta_muj*cos(n_muj*qj + phi_muj) (default 10 %, 8 periods per revolution): an effect the controllers' model lacks (docs/unmodeled.md)"
  annotation(Documentation(info="<html><p>
A copy of the shipped package (without its Tests) with one effect more: the dry friction
of each joint, (mu + mu_s*exp(-(qd/v_st)^2))*sgn(qd), is multiplied by
1 + beta_mu*cos(n_mu*q + phi_mu) (Components.Friction, which now reads the joint angle).
The preload of the output bearing and the contact of the splines vary around a revolution
(eccentricity: 1 to 2 periods; rollers passing the load zone: about half the number of
rollers); 10 % and 8 periods per revolution (0.79 rad) are the default. The variation is
beta_mu*mu: with the paper's default friction (mu = 0.8 mN.m) negligible, with a real
harmonic drive's (Table 1 case 2: mu = 0.32 N.m) 0.032 N.m, 1 to 2 % of the torque limit.
beta_mu1, beta_mu2 = 0 give the shipped arm.
</p></html>"));
end ContourArm;
