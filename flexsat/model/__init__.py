"""The reduced model (rigid 6-DOF plus truncated global modes), the controller interface and the reference maneuvers."""
