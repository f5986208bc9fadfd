"""The layers point down only, optional libraries load only where used, and the public API is
what the README says (issue: architecture)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: The layers are the folders, top down: a module imports only from its own folder and the folders
#: above it. ``flexsat`` (the facade) and ``flexsat.__main__`` sit below everything.
FOLDERS = ("common", "structure", "model", "dynamics", "hardware", "sim", "controllers", "app", "viz", "cli")
RANK = {name: i for i, name in enumerate(FOLDERS)} | {"facade": len(FOLDERS)}
HEAVY = ("control", "casadi", "rerun", "matplotlib", "dask", "distributed", "tqdm")


def _module_name(path: Path) -> str:
    """The import name: the top-level folder ``controllers/`` installs as ``flexsat.controllers``."""
    parts = path.relative_to(ROOT).with_suffix("").parts
    if parts[0] == "controllers":
        parts = ("flexsat", *parts)
    return ".".join(parts[:-1]) if parts[-1] == "__init__" else ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for pkg in ("flexsat", "controllers") for p in (ROOT / pkg).rglob("*.py")}


def _imports(name: str, path: Path, top_level_only: bool = False) -> set[str]:
    """Every module imported anywhere in the file (function-level imports included, unless
    ``top_level_only``)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    tree = ast.parse(path.read_text())
    for node in (tree.body if top_level_only else ast.walk(tree)):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            # "from pkg import sub" imports the submodule; "from pkg import Name" the package itself
            subs = {f"{base}.{alias.name}" for alias in node.names}
            found.update(subs & MODULE_NAMES if subs & MODULE_NAMES else {base})
    return found


MODULE_NAMES = set(_modules())


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: {m for m in _imports(name, path) if m in modules} for name, path in modules.items()}


def _runtime_graph() -> dict[str, set[str]]:
    """What importing each module executes: its imports, plus, for a module outside a package, that
    package's ``__init__`` when it imports one of its modules (Python runs it then, mid-import; a
    package's own modules find it initialised first). The facade's lazy names are not imported."""
    graph = {}
    for name, path in _modules().items():
        deps = {m for m in _imports(name, path, top_level_only=(name == "flexsat")) if m in MODULE_NAMES}
        deps |= {m.split(".")[0] for m in deps if "." in m and m.split(".")[0] != name.split(".")[0]}
        graph[name] = deps - {name}
    return graph


def _layer(module: str) -> str:
    """The folder a module lives in (``flexsat.dynamics.stepper`` -> "dynamics")."""
    parts = module.split(".")
    if module in ("flexsat", "flexsat.__main__"):
        return "facade"
    return parts[1]


def test_every_module_lives_in_a_layer_folder():
    """No module sits loose at the top of flexsat/ (only the facade and ``__main__``)."""
    loose = [m for m in _modules() if _layer(m) not in RANK]
    assert loose == []
    assert sorted(p.name for p in (ROOT / "flexsat").glob("*.py")) == ["__init__.py", "__main__.py"]


def test_imports_point_down_only():
    bad = [(m, dep) for m, deps in _graph().items() for dep in deps
           if RANK[_layer(dep)] > RANK[_layer(m)] and not (m == "flexsat" or dep == "flexsat.controllers")]
    assert bad == []


def test_a_folder_imports_no_layer_package_facade():
    """A module imports the modules of a folder, not the folder's ``__init__`` (kept to a docstring)."""
    for sub in FOLDERS[:-1]:
        init = ROOT / ("controllers" if sub == "controllers" else f"flexsat/{sub}") / "__init__.py"
        tree = ast.parse(init.read_text())
        imports = [n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))]
        assert imports == [], f"{init} imports"


def test_no_module_imports_the_facade():
    """Inside the project, imports name the module (``flexsat.structure.modes``), never ``from flexsat import``."""
    users = [m for m, deps in _graph().items() if "flexsat" in deps and m != "flexsat"]
    assert users == []


def test_import_graph_has_no_cycle():
    graph = _runtime_graph()
    state: dict[str, int] = {}

    def visit(node: str, trail: list[str]) -> None:
        state[node] = 1
        for dep in sorted(graph[node]):
            if state.get(dep) == 1:
                pytest.fail("import cycle: " + " -> ".join(trail[trail.index(dep):] + [dep]))
            if dep not in state:
                visit(dep, trail + [dep])
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])


def test_heavy_libraries_are_imported_only_where_used():
    """control only in flexsat.controllers.lqr (and the state-space exports of the model and of the structural
    filter), casadi only in flexsat.controllers.mpc, rerun only in telemetry, matplotlib only in plots (and the CLI
    adapters that call them)."""
    allowed = {"control": {"flexsat.controllers.lqr", "flexsat.model.reduced", "flexsat.controllers.filters"},
               "casadi": {"flexsat.controllers.mpc", "flexsat.dynamics.stepper", "flexsat.dynamics.loop",
                          "flexsat.dynamics.build", "flexsat.dynamics.equations"},
               "rerun": {"flexsat.viz.telemetry", "flexsat.cli.simulate"}, "matplotlib": {"flexsat.viz.plots"},
               "dask": {"flexsat.cli.campaign"}, "distributed": {"flexsat.cli.campaign"},
               "tqdm": {"flexsat.cli.campaign"}}
    for name, path in _modules().items():
        heavy = {m.split(".")[0] for m in _imports(name, path)} & set(HEAVY)
        for lib in heavy:
            assert name in allowed[lib], f"{name} imports {lib}"


BLOCKED_RUN = """
import sys
for name in {heavy!r}:
    sys.modules[name] = None  # any import of it fails
from flexsat import load_scenario, run_scenario
from flexsat.app.scenario import replace_section
sc = replace_section(load_scenario({path!r}), "simulation", t_final=20.0, method="linear")
run = run_scenario(sc)
print(run.scenario.controller.type, run.result.t.size, round(run.metrics.max_torque_nm, 6))
"""


def test_pd_scenario_runs_with_the_heavy_libraries_blocked():
    code = BLOCKED_RUN.format(heavy=HEAVY, path=str(ROOT / "scenarios" / "slew_y_pd.toml"))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    ctype, samples, peak = proc.stdout.split()
    assert ctype == "pd" and int(samples) == 201 and float(peak) > 0


def test_flexsat_modes_imports_no_heavy_library():
    code = ("import sys; from flexsat.cli.main import main; main(['modes', '--count', '2']); "
            f"print([m for m in {HEAVY!r} if m in sys.modules])")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert proc.stdout.strip().splitlines()[-1] == "[]"


def test_public_api_names_the_readme_uses():
    import flexsat

    for name in ("Spacecraft", "solve_global_modes", "reduced_model", "ReducedModel", "Slew", "simulate",
                 "SimulationResult", "load_scenario", "run_scenario"):
        assert name in flexsat.__all__ and hasattr(flexsat, name)
    assert not {"positive", "int_range", "bortz_rate"} & set(flexsat.__all__)


@pytest.mark.parametrize("module", sorted(MODULE_NAMES - {"flexsat.__main__"}))
def test_each_module_imports_first_in_a_fresh_interpreter(module):
    proc = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr.strip().splitlines()[-1]


def test_package_version_matches_the_installed_metadata():
    import importlib.metadata

    import flexsat

    assert importlib.metadata.version("flexsat") == flexsat.__version__
