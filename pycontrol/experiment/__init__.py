"""Experiments: scenario files (schema), the controller registry, the stages a run asks
for (training, keyed by content and cached), the runner, reports and the paper's Table 1."""
