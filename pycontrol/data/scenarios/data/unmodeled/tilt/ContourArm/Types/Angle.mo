within ContourArm.Types;
type Angle = Real(final quantity="Angle", final unit="rad", displayUnit="deg") "Joint angle";
