"""The controller's nominal model of the arm: dynamics (paper eqs. 3-6, 12-15, one CasADi
definition) and kinematics (eqs. 7, 11)."""
