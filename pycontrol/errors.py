"""Exception types of the toolkit: one per layer, each carrying a message that names
what is wrong and where."""


class ContourError(Exception):
    """Base class of every error the toolkit raises on purpose."""


class ModelError(ContourError):
    """The Modelica source cannot be turned into an explicit ODE."""


class PlantError(ContourError):
    """The plant FMU refused a call: bad parameter, non-finite input, solver failure.

    The message is the FMU's own logged message (or the driver's), verbatim.
    """
