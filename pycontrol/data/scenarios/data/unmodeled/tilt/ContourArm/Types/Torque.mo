within ContourArm.Types;
type Torque = Real(final quantity="Torque", final unit="N.m") "Torque";
