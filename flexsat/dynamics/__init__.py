"""Equations of motion of the reduced model and their integrators (numpy and compiled)."""
