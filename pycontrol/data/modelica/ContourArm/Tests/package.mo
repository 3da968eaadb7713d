within ContourArm;
package Tests "Closed test models (inline input signals, experiment annotations): components first, then the whole arm"
  annotation(Documentation(info="<html><p>
Each model is closed (no inputs) so that any Modelica tool can simulate it as is;
tests/test_modelica_tests.py simulates them with rumoca and compares with analytic
solutions, with independent NumPy models and with the plant FMU.
</p></html>"));
end Tests;
