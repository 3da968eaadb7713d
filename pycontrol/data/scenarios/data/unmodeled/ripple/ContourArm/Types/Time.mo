within ContourArm.Types;
type Time = Real(final quantity="Time", final unit="s") "Time";
