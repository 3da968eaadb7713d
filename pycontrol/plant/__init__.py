"""The plant: the servo arm authored in Modelica, exported as an FMU, simulated.

* :mod:`pycontrol.plant.modelica`: the Modelica source (pymoca) as an explicit ODE.
* :mod:`pycontrol.plant.fmu`: that ODE as CasADi C code in an FMU (FMI 3.0, ME and CS).
* :mod:`pycontrol.plant.fmu_cache`: that FMU built once per cache folder (:func:`default_fmu`).
* :mod:`pycontrol.plant.result`: the simulation contract (held commands, :class:`PlantResult`).
* :mod:`pycontrol.plant.fmu_driver`: load and simulate the FMU under held commands
  (:func:`simulate`, :class:`Fmu`; CVODE for Model Exchange), with
  :mod:`pycontrol.plant.fmi_versions` (FMI 3.0 and 2.0 alike).
* :mod:`pycontrol.plant.reference`: the CasADi reference simulation (:func:`reference_simulate`).
* :mod:`pycontrol.plant.parameters`: the FMU's declared parameters (:func:`parameter_info`).
* :mod:`pycontrol.plant.fmi_sim_io`: commands as a held-input CSV for fmi-sim.
* :mod:`pycontrol.plant.plots`: figures of a response.
* :mod:`pycontrol.plant.validation`: the FMU against that reference (``pycontrol check-plant``).
"""

from pycontrol.plant.fmi_sim_io import write_held_input_csv
from pycontrol.plant.fmu_cache import default_fmu
from pycontrol.plant.fmu_driver import Fmu, simulate
from pycontrol.plant.parameters import ParameterInfo, parameter_info
from pycontrol.plant.reference import reference_simulate
from pycontrol.plant.result import INPUTS, PlantResult

__all__ = ["INPUTS", "Fmu", "ParameterInfo", "PlantResult", "default_fmu", "parameter_info", "reference_simulate", "simulate",
           "write_held_input_csv"]
