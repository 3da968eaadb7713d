"""The plant: the servo arm authored in Modelica, exported as an FMU, simulated.

* :mod:`pycontrol.plant.modelica`: the Modelica source (pymoca) as an explicit ODE.
* :mod:`pycontrol.plant.fmu`: that ODE as CasADi C code in an FMU (FMI 3.0, ME and CS).
* :mod:`pycontrol.plant.simulation`: load and simulate the FMU under held commands
  (:func:`simulate`, :class:`Fmu`), and the CasADi reference simulation.
* :mod:`pycontrol.plant.validation`: the FMU against that reference (``pycontrol check-plant``).
"""

from pycontrol.plant.simulation import (INPUTS, Fmu, ParameterInfo, PlantResult, default_fmu, parameter_info,
                                        reference_simulate, simulate, write_held_input_csv)

__all__ = ["INPUTS", "Fmu", "ParameterInfo", "PlantResult", "default_fmu", "parameter_info", "reference_simulate", "simulate",
           "write_held_input_csv"]
