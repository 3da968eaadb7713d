within ContourArm.Types;
type AngularAcceleration = Real(final quantity="AngularAcceleration", final unit="rad/s2") "Joint angular acceleration";
