"""Feedforward controllers (taught data, MTD, nominal inverse, the Gaussian network),
the command hold they share (:mod:`~pycontrol.control.hold`), the one function that drives
a controller on the plant (:func:`~pycontrol.control.drive.drive`), and teaching on the
plant (:mod:`~pycontrol.control.teaching`)."""
