"""Docstrings stay honest: every public function, class and method documents each of its parameters
in a numpydoc ``Parameters`` section (after python-control's ``control/tests/docstrings_test.py``)."""

from __future__ import annotations

import importlib
import inspect
import re

import pytest

#: Modules whose ``__all__`` is the public API (adapters expose only ``main``).
PUBLIC_MODULES = (
    "flexsat", "flexsat.common.params", "flexsat.common.rotations", "flexsat.structure.spacecraft",
    "flexsat.structure.modes", "flexsat.structure.cantilever", "flexsat.structure.modal_identities",
    "flexsat.structure.sweep", "flexsat.structure.convergence", "flexsat.model.reduced",
    "flexsat.dynamics.equations", "flexsat.model.interface", "flexsat.sim.plants", "flexsat.sim.simulator",
    "flexsat.model.maneuver", "flexsat.sim.result", "flexsat.app.scenario", "flexsat.app.run",
    "flexsat.app.controller_types", "flexsat.app.dispersions", "flexsat.app.campaign",
    "flexsat.dynamics.stepper", "flexsat.dynamics.loop", "flexsat.controllers.stages", "flexsat.hardware.actuators",
    "flexsat.hardware.sensors", "flexsat.hardware.estimator", "flexsat.hardware.disturbances",
    "flexsat.hardware.suite", "flexsat.controllers.base", "flexsat.controllers.design",
    "flexsat.controllers.lqr", "flexsat.controllers.mpc", "flexsat.controllers.pd",
    "flexsat.controllers.shaping", "flexsat.controllers.open_loop", "flexsat.controllers.margins",
    "flexsat.dynamics.effector", "flexsat.common.layout", "flexsat.hardware.reaction_wheels",
    "flexsat.hardware.effectors", "flexsat.model.feedforward", "flexsat.common.cache",
)


def _public_objects():
    seen = {}
    for mod_name in PUBLIC_MODULES:
        module = importlib.import_module(mod_name)
        for name in module.__all__:
            obj = getattr(module, name)
            if inspect.isfunction(obj) or inspect.isclass(obj):
                seen.setdefault(f"{obj.__module__}.{obj.__qualname__}", obj)
                if inspect.isclass(obj):
                    for attr, member in vars(obj).items():
                        if not attr.startswith("_") and inspect.isfunction(member) or isinstance(member, classmethod):
                            func = member.__func__ if isinstance(member, classmethod) else member
                            seen.setdefault(f"{obj.__module__}.{obj.__qualname__}.{attr}", func)
    return seen


OBJECTS = _public_objects()


def _documented_names(doc: str) -> set[str]:
    """Names listed in the Parameters (or, for a class, Attributes) sections."""
    names: set[str] = set()
    for section in re.split(r"\n\s*(?=\w[\w ]*\n\s*-{3,})", doc):
        head = section.strip().splitlines()[0].strip() if section.strip() else ""
        if head not in ("Parameters", "Attributes", "Other Parameters"):
            continue
        for line in section.splitlines()[2:]:
            m = re.match(r"^(\*{0,2}[A-Za-z_][\w, *]*?)\s*(?::|$)", line)  # names at column 0
            if m:
                names.update(n.strip().lstrip("*") for n in m.group(1).split(","))
    return names


def _parameters(obj) -> list[str]:
    if inspect.isclass(obj) and not getattr(obj.__init__, "__module__", "").startswith("flexsat"):
        return []  # an inherited builtin constructor (an exception class, a Protocol)
    target = obj.__init__ if inspect.isclass(obj) else obj
    try:
        sig = inspect.signature(target)
    except (TypeError, ValueError):  # pragma: no cover - builtins
        return []
    return [p.name for p in sig.parameters.values() if p.name not in ("self", "cls")]


@pytest.mark.parametrize("name", sorted(OBJECTS))
def test_public_object_has_a_docstring_listing_its_parameters(name):
    obj = OBJECTS[name]
    doc = inspect.getdoc(obj) if inspect.isclass(obj) else obj.__doc__
    assert doc and doc.strip(), f"{name} has no docstring"
    params = _parameters(obj)
    if inspect.isclass(obj) and obj.__init__ is object.__init__:
        params = []
    if inspect.isfunction(obj) and obj.__name__ in ("__call__",):
        params = []
    if not params:
        return
    documented = _documented_names(inspect.cleandoc(doc))
    missing = [p for p in params if p not in documented]
    assert not missing, f"{name}: parameters {missing} are not in its Parameters section"


def test_the_checker_finds_an_undocumented_parameter():
    def documented(a, b):
        """Something.

        Parameters
        ----------
        a : float
            The b of it.
        """

    assert _documented_names(inspect.cleandoc(documented.__doc__)) == {"a"}


def test_the_meta_test_sees_the_api():
    assert "flexsat.sim.simulator.simulate" in OBJECTS and "flexsat.controllers.lqr.LQR" in OBJECTS
    assert len(OBJECTS) > 60
