"""Actuators, sensors, estimators and external disturbances."""
