within ContourArm;
package Types "SI types used by the arm (self-contained, no MSL dependency)"
end Types;
