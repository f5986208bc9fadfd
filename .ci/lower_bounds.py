"""Print a pip constraints file pinning every dependency of pyproject.toml at its lower bound.

``python .ci/lower_bounds.py [extra ...] > constraints.txt`` then ``pip install -c constraints.txt
'.[test]'`` installs the oldest versions flexsat declares it supports; .ci/run tests that end too.
"""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def lower_bounds(extras: list[str]) -> list[str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    requirements = list(project["dependencies"])
    for extra in extras:
        requirements += project["optional-dependencies"][extra]
    pins = []
    for req in requirements:
        match = re.match(r"^\s*([A-Za-z0-9_.-]+)(\[[^\]]*\])?\s*(.*)$", req)
        name, spec = match.group(1), match.group(3)
        low = re.search(r">=\s*([^,;\s]+)", spec)
        if low is None:
            sys.exit(f"lower_bounds: {req!r} has no lower bound (every dependency needs a tested range)")
        if "<" not in spec:
            sys.exit(f"lower_bounds: {req!r} has no upper bound (every dependency needs a tested range)")
        pins.append(f"{name}=={low.group(1)}")
    return pins


if __name__ == "__main__":
    print("\n".join(lower_bounds(sys.argv[1:])))
