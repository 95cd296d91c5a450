"""Evaluation: measures of a run against reference poses (alignment, trajectory error, ...)."""
