"""The Ritz core: the spacecraft's structure, the characteristic orthogonal polynomials, the assembled
matrices and the global modes (Eqs. 1-37 of the paper)."""
