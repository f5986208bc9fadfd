"""The plants, the closed-loop simulator and its results."""
