within ContourArm.Types;
type Length = Real(final quantity="Length", final unit="m") "Length";
