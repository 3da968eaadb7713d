within ContourArm.Types;
type TorqueConstant = Real(final unit="N.m.s2/rad") "Torque coefficient Kt of eq. 3 (torque per velocity-loop output)";
