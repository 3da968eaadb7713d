"""Feedforward controllers (taught data, MTD, nominal inverse, the Gaussian network),
the one function that drives a controller on the plant (:func:`~pycontrol.control.drive.drive`),
and teaching on the plant (:mod:`~pycontrol.control.teaching`)."""
