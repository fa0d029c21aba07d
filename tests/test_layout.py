"""The code's layout as docs/layout.md states it: small modules and functions, one door into each
package, and an import graph without circles whose layers import only downwards (the command
above the tools, the tools above the library)."""

import ast
import pathlib

import pytest

SOURCE = pathlib.Path(__file__).resolve().parent.parent / "src"
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 60
INTERNALS = "phongfit.internals"  # the one documented internal module: tests and benchmarks read it
# from the top down; the rest is the library, below them all
LAYERS = ("phongfit.__main__", "phongfit._cli", "phongfit.tools")


def _modules() -> dict[str, tuple[pathlib.Path, bool]]:
    """Every module of the package by its dotted name: (its file, whether it is a package)."""
    found = {}
    for path in sorted(SOURCE.rglob("*.py")):
        parts = list(path.relative_to(SOURCE).with_suffix("").parts)
        package = parts[-1] == "__init__"
        found[".".join(parts[:-1] if package else parts)] = (path, package)
    return found


MODULES = _modules()


def _imports(name: str) -> list[tuple[str, str | None, int]]:
    """(the module imported, the name taken from it or None, line) for each import in `name`,
    at module level or inside functions, relative imports resolved."""
    path, package = MODULES[name]
    here = name.split(".") if package else name.split(".")[:-1]
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found += [(a.name, None, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = here[: len(here) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            for a in node.names:
                child = f"{module}.{a.name}"
                found.append((child, None, node.lineno) if child in MODULES else (module, a.name, node.lineno))
    return found


def _edges() -> dict[str, set[str]]:
    """Which of the package's modules each imports (a module's own packages left out: importing
    a module imports them first, whatever it says)."""
    return {
        name: {m for m, _, _ in _imports(name) if m in MODULES and m != name and not name.startswith(m + ".")}
        for name in MODULES
    }


def _circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index, low, stack, on_stack, circles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while not component or component[-1] != v:
                component.append(stack.pop())
                on_stack.discard(component[-1])
            if len(component) > 1:
                circles.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return circles


def _layer(name: str) -> int:
    return next((k for k, top in enumerate(LAYERS) if name == top or name.startswith(top + ".")), len(LAYERS))


def _package_of(name: str) -> str:
    return name if MODULES[name][1] else name.rpartition(".")[0]


def test_modules_are_small():
    sizes = {name: len(path.read_text(encoding="utf-8").splitlines()) for name, (path, _) in MODULES.items()}
    assert {n: s for n, s in sizes.items() if s > MAX_MODULE_LINES} == {}


def test_functions_are_small():
    long = []
    for name, (path, _) in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                body = node.body
                if isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) and len(body) > 1:
                    body = body[1:]  # the docstring
                if body[-1].end_lineno - body[0].lineno + 1 > MAX_FUNCTION_LINES:
                    long.append(f"{name}:{node.lineno} {node.name}")
    assert long == []


def _reaches() -> list[str]:
    """Where a package's private modules (`_fit._solve`), any module's private names (`_log`) and a
    dependency's private modules are used outside their own package (`internals` exempt)."""
    reaching = []
    for name in MODULES:
        if name == INTERNALS:
            continue
        for module, taken, line in _imports(name):
            if not module.startswith("phongfit"):
                if (taken or "").startswith("_") or any(p.startswith("_") for p in module.split(".")[1:]):
                    reaching.append(f"{name}:{line} a dependency's private {module}.{taken or ''}")
                continue
            owner = _package_of(module) if module in MODULES else module
            private_module = module in MODULES and not MODULES[module][1] and module.rpartition(".")[2].startswith("_")
            outside = not (name == owner or name.startswith(owner + "."))
            if private_module and outside and owner != "phongfit" and _package_of(module) != "phongfit":
                reaching.append(f"{name}:{line} {module}")
            if taken is not None and taken.startswith("_") and taken != "__version__":
                reaching.append(f"{name}:{line} {module}.{taken}")
    return reaching


def test_no_module_reaches_into_another_package():
    assert _reaches() == []


def test_the_import_graph_has_no_circle():
    assert _circles(_edges()) == []


def test_no_module_imports_a_layer_above_it():
    upwards = [
        f"{name} imports {other}"
        for name, others in _edges().items()
        for other in others
        if _layer(other) < _layer(name) and name != INTERNALS
    ]
    assert upwards == []


@pytest.mark.parametrize(
    "source, found",
    [
        ("from ._fit._solve import live_steps\n", "phongfit._fit._solve"),
        ("from .bench import _log\n", "phongfit.tools.bench._log"),
        ("from equinox._module._flatten import MISSING\n", "equinox._module._flatten"),
    ],
)
def test_the_door_check_sees_a_reach(tmp_path, monkeypatch, source, found):
    """The check itself: each kind of reach, written into a module, is reported."""
    where = "phongfit.tools.probe" if "bench" in source else "phongfit.probe"
    path = tmp_path / "probe.py"
    path.write_text(source)
    monkeypatch.setitem(MODULES, where, (path, False))
    assert any(found in reach for reach in _reaches())


def test_the_circle_check_sees_a_circle():
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
