"""The package's layers, read from the source: which subpackage may import which, no
private names across packages, no import cycles, no module over 600 lines, no project
history in the code's comments, and the public surface of ``edla_jax/__init__.py``.

Every module of ``edla_jax/`` is parsed (not imported) and its imports resolved to
absolute module names; imports under ``if TYPE_CHECKING:`` are type hints only and do not
count as dependencies.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "edla_jax"
TESTS = Path(__file__).resolve().parent
LAYERS = ("models", "dynamics", "simulation", "theory", "guidance", "optimise", "dispersion", "config", "io", "plots", "jobs", "cli")
THIRD_PARTY_UI = ("pydantic", "tqdm", "matplotlib")


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_package(path: Path) -> bool:
    return path.name == "__init__.py"


def _type_checking_blocks(tree: ast.AST) -> set[int]:
    """Line numbers of the statements inside ``if TYPE_CHECKING:`` blocks."""
    lines = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            for child in node.body:
                for sub in ast.walk(child):
                    if hasattr(sub, "lineno"):
                        lines.add(sub.lineno)
    return lines


def _imports(path: Path) -> list[tuple[str, list[str], int]]:
    """``(absolute module, imported names, line)`` of every import outside TYPE_CHECKING."""
    tree = ast.parse(path.read_text(), filename=str(path))
    hints = _type_checking_blocks(tree)
    here = _module_name(path)
    package = here if _is_package(path) else here.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(tree):
        if getattr(node, "lineno", None) in hints:
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                out.append((alias.name, [], node.lineno))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out.append((module, [a.name for a in node.names], node.lineno))
    return out


MODULES = sorted(PACKAGE.rglob("*.py"))
IMPORTS = {_module_name(p): _imports(p) for p in MODULES}
PATHS = {_module_name(p): p for p in MODULES}


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "edla_jax" and parts[1] in LAYERS else None


def _targets(module: str, names: list[str]) -> list[str]:
    """The project modules an import statement reaches (``from pkg import submodule``
    reaches the submodule)."""
    if not module.startswith("edla_jax"):
        return []
    submodules = [f"{module}.{name}" for name in names if f"{module}.{name}" in PATHS]
    # Importing a submodule runs its package's __init__ first, as ``from pkg.sub import
    # x`` does; neither is counted as an edge to the package (it is the parent).
    if names and len(submodules) == len(names):
        return submodules
    return [module, *submodules]


def _dependencies(module: str) -> set[str]:
    deps = set()
    for target, names, _ in IMPORTS[module]:
        deps.update(_targets(target, names))
    return deps


FORBIDDEN = {
    "models": {"dynamics", "simulation", "theory", "guidance", "optimise", "dispersion", "config", "io", "plots", "jobs",
               "cli"},
    "dynamics": {"simulation", "theory", "guidance", "optimise", "dispersion", "config", "io", "plots", "jobs", "cli"},
    "simulation": {"theory", "guidance", "optimise", "dispersion", "config", "io", "plots", "jobs", "cli"},
    "theory": {"guidance", "optimise", "dispersion", "config", "io", "plots", "jobs", "cli"},
    "guidance": {"theory", "optimise", "dispersion", "config", "io", "plots", "jobs", "cli"},
    "optimise": {"config", "io", "plots", "jobs", "cli"},
    "dispersion": {"optimise", "config", "io", "plots", "jobs", "cli"},
    "config": {"io", "plots", "jobs", "cli"},
    "io": {"guidance", "optimise", "dispersion", "config", "plots", "jobs", "cli"},
    "plots": {"guidance", "optimise", "dispersion", "config", "io", "jobs", "cli"},
    "jobs": {"plots", "cli"},
    "cli": set(),
}
NO_UI = {"models", "dynamics", "simulation", "theory", "guidance", "optimise", "dispersion"}


@pytest.mark.parametrize("module", sorted(m for m in IMPORTS if _layer(m)))
def test_layers_import_only_the_layers_below(module):
    layer = _layer(module)
    for target, names, line in IMPORTS[module]:
        for reached in _targets(target, names):
            other = _layer(reached)
            assert other not in FORBIDDEN[layer], f"{module}:{line} imports {reached} ({layer} may not import {other})"
        if layer in NO_UI:
            assert target.split(".")[0] not in THIRD_PARTY_UI, f"{module}:{line} imports {target}"
        if layer in ("optimise", "dispersion"):
            assert "ConfigError" not in names, f"{module}:{line} imports ConfigError"


@pytest.mark.parametrize("module", sorted(m for m in IMPORTS if _layer(m) in ("optimise", "dispersion")))
def test_applications_raise_no_config_error(module):
    assert "ConfigError" not in PATHS[module].read_text(), module


def test_only_the_main_module_imports_the_command_line():
    for module, imports in IMPORTS.items():
        if _layer(module) == "cli" or module == "edla_jax.__main__":
            continue
        for target, names, line in imports:
            for reached in _targets(target, names):
                assert _layer(reached) != "cli", f"{module}:{line} imports {reached}"


@pytest.mark.parametrize("module", sorted(IMPORTS))
def test_no_private_name_is_imported_from_another_package(module):
    own = _layer(module)
    for target, names, line in IMPORTS[module]:
        if not target.startswith("edla_jax") or _layer(target) == own:
            continue
        private = [n for n in names if n.startswith("_")]
        private += [part for part in target.split(".") if part.startswith("_") and part != "__init__"]
        assert not private, f"{module}:{line} imports {private} from {target}"


def test_no_import_cycles():
    graph = {m: {d for d in _dependencies(m) if d in IMPORTS and d != m} for m in IMPORTS}
    # A package's __init__ re-exports its submodules: the edge from a submodule back to
    # its own package __init__ would be a cycle only if that submodule imported the
    # package itself, which is what is checked.
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycle = stack[stack.index(d):] + [d]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_module_over_600_lines(path):
    assert len(path.read_text().splitlines()) <= 600, path


HISTORY = re.compile(r"\bissue[ -]?#?\d+|\btried and reverted\b|\bsession\b|\bbefore the redesign\b", re.IGNORECASE)


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_comments_and_docstrings_record_no_project_history(path):
    for k, line in enumerate(path.read_text().splitlines(), start=1):
        assert not HISTORY.search(line), f"{path}:{k}: {line.strip()}"


def test_every_subpackage_says_what_it_may_import():
    for layer in LAYERS:
        doc = ast.get_docstring(ast.parse((PACKAGE / layer / "__init__.py").read_text()))
        assert doc and "import" in doc, layer


def _public_table():
    tree = ast.parse((PACKAGE / "__init__.py").read_text())
    hinted = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            for imp in node.body:
                assert isinstance(imp, ast.ImportFrom) and imp.level == 1
                for alias in imp.names:
                    assert alias.asname == alias.name, f"renamed alias {alias.name} as {alias.asname}"
                    hinted[alias.name] = imp.module
    table = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "_SUBPACKAGE_OF":
            table = ast.literal_eval(node.value)
    return hinted, table


def test_public_surface_is_explicit_and_equal_to_the_lazy_table():
    hinted, table = _public_table()
    assert hinted == table


def test_every_public_name_resolves_and_keeps_its_name():
    import edla_jax as ej

    hinted, _ = _public_table()
    for name, subpackage in hinted.items():
        value = getattr(ej, name)
        assert getattr(__import__(f"edla_jax.{subpackage}", fromlist=[name]), name) is value
        qualname = getattr(value, "__name__", name)
        assert qualname.split(".")[-1] == name or not callable(value), (name, qualname)


def test_importing_the_package_sets_no_environment_variable():
    import os
    import subprocess
    import sys

    code = ("import os, json; before = dict(os.environ); import edla_jax; "
            "print(json.dumps(sorted(k for k in os.environ if os.environ.get(k) != before.get(k))))")
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True,
                         cwd=str(PACKAGE.parent)).stdout
    assert out.strip() == "[]"


TEST_FILES = sorted(p for p in TESTS.rglob("*.py"))


@pytest.mark.parametrize("path", TEST_FILES, ids=lambda p: str(p.relative_to(TESTS)))
def test_tests_import_private_names_only_of_the_package_they_test(path):
    folder = path.relative_to(TESTS).parts[0] if len(path.relative_to(TESTS).parts) > 1 else None
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("edla_jax"):
            private = [a.name for a in node.names if a.name.startswith("_")]
            private += [p for p in node.module.split(".") if p.startswith("_")]
            if private:
                assert folder is not None and _layer(node.module) == folder, (
                    f"{path.name}:{node.lineno} imports {private} from {node.module}")


@pytest.mark.parametrize("namespace, first, absent", [
    ("jobs", "run_simulate", ("edla_jax.jobs.optimise", "edla_jax.optimise")),
    ("plots", "plot_trajectory", ("edla_jax.plots.ascent", "edla_jax.theory")),
])
def test_the_job_and_figure_namespaces_load_each_module_on_first_use(namespace, first, absent):
    """``edla_jax.jobs`` and ``edla_jax.plots`` import a name's module when the name is
    first used: every public name resolves to the object of the module it names, and a
    command's job or figures do not load the others' (``run_simulate`` without the
    optimisers, the trajectory figures without the staging figures' theory)."""
    import subprocess
    import sys

    script = (
        "import importlib, sys\n"
        f"import edla_jax.{namespace} as space\n"
        f"from edla_jax.{namespace} import {first}\n"
        f"assert not {{m for m in {absent!r} if m in sys.modules}}\n"
        "for name in space.__all__:\n"
        f"    module = importlib.import_module('edla_jax.{namespace}.' + space._MODULES[name])\n"
        "    assert getattr(space, name) is getattr(module, name), name\n"
        "assert sorted(space.__all__) == sorted(n for n in dir(space) if n in space._MODULES)\n"
        "print(len(space.__all__))\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
                          cwd=PACKAGE.parent)
    assert done.returncode == 0, done.stderr[-2000:]
    assert int(done.stdout) >= 20
