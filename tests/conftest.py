"""Shared fixtures and published-data loaders."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from flexsat import Spacecraft, solve_global_modes

DATA = Path(__file__).parent / "data"
#: The shipped scenario files.
SCENARIOS = sorted((Path(__file__).parent.parent / "scenarios").glob("*.toml"))


class ZeroTorque:
    """A controller that commands no torque: free motion (or motion under disturbances alone)."""

    name = "zero"

    def reset(self, context):
        pass

    def __call__(self, t, measurement, reference):
        from flexsat.model.interface import ControlOutput

        return ControlOutput(torque=np.zeros(3))


def read_table(name: str) -> list[dict[str, str]]:
    """Rows of a published table in ``tests/data`` (lines starting with # are its source notes)."""
    with open(DATA / name, newline="") as fh:
        return list(csv.DictReader(line for line in fh if not line.startswith("#")))


@pytest.fixture(scope="session")
def table2() -> Spacecraft:
    return Spacecraft.table2()


@pytest.fixture(scope="session")
def modes_11x7(table2):
    return solve_global_modes(table2, 11, 7)


@pytest.fixture(scope="session")
def loop_cache(tmp_path_factory):
    """One temporary compile cache ($XDG_CACHE_HOME) for the session's compiled-loop tests: each structure
    compiles once (a few seconds) and later tests load it."""
    import os

    path = tmp_path_factory.mktemp("loop-cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(path))
        yield path
    os.environ.get("XDG_CACHE_HOME")  # restored by the context
