within ContourArm.Types;
type RotationalDampingConstant = Real(final quantity="RotationalDampingConstant", final unit="N.m.s/rad") "Viscous friction coefficient";
