within ContourArm.Types;
type AngularVelocity = Real(final quantity="AngularVelocity", final unit="rad/s") "Joint angular velocity";
