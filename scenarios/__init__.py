"""The shipped scenarios (TOML files), found by name: ``flexsat simulate slew_y_wheels``."""
