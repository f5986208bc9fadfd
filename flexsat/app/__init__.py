"""The application layer: scenarios, runs, requirements, robustness and campaigns."""
