within ContourArm.Types;
type PositionGain = Real(final unit="1/s") "Position loop gain";
