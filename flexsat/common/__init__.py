"""Foundations every layer uses: parameter declaration and validation, rotations, atomic file output."""
