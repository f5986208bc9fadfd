"""Attitude-maneuver and vibration-suppression controllers for flexsat (LQR, MPC, baselines)."""
