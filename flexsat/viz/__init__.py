"""Adapters for looking at results: plots (matplotlib) and telemetry (rerun)."""
