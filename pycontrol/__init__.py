"""pycontrol: high-precision contour control of a two-link servo arm.

Layers, in the direction data flows (see README):
``modelica`` / ``fmu`` / ``plant`` (the arm), ``dynamics`` (nominal model),
``kinematics`` / ``paths`` / ``trajectory`` (realizable objective trajectories),
``gnn`` / ``controllers`` (feedforward), ``metrics``, ``scenario`` / ``report`` / ``cli``.
"""

__version__ = "0.1.0"
