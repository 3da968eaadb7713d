"""The controller and the plant for other tool chains: FMUs and an SSP system.

* :mod:`pycontrol.export.controller_fmu`: a controller and its objective trajectory as a
  Co-Simulation FMU (FMI 3.0 or 2.0), outputs ``u1, u2`` held per step.
* :mod:`pycontrol.export.system`: a scenario's plant and controller FMUs and ``system.ssp``
  (SSP 1.0), what ``pycontrol export`` writes.
"""
