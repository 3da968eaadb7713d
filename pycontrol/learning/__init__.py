"""The Gaussian network of eq. 16 (:mod:`~pycontrol.learning.network`: form, appendix
initialization, files) and its fits to teaching patterns (:mod:`~pycontrol.learning.training`)."""
