within ContourArm.Types;
type VelocityGain = Real(final unit="1/s") "Velocity loop gain";
