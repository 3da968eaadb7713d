within ContourArm;
package Components "Parts of the servo arm, each tested on its own in Tests"
end Components;
