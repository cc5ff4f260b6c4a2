"""The package's layers, checked from the source: no import runs up, no package cycle, no private
name crosses a module, no function over 100 lines.

The layers, lowest first (each may import only those below it, and itself):

    files < sim < policy < planners < evaluation < learn < experiments < app

`parafoil_rl/__init__.py` and `parafoil_rl/wrappers.py` are the public face on top. Lazy imports
inside functions count like any other. The exceptions: the package's own `__version__` (metadata,
imported by the layers that record it), and a module's `if __name__ == "__main__":` block (the old
`python -m` invocations, which run the command of the same name).

For example, `sim/gym_env.py` once imported `draw_scenario` from `app/plots.py`; that line,

    from parafoil_rl.app.plots import draw_scenario      # in parafoil_rl/sim/gym_env.py

is reported as "parafoil_rl.sim.gym_env (sim) imports parafoil_rl.app.plots (app)".
`test_a_deliberate_upward_import_is_caught` runs the same check on that line.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
LAYERS = ("files", "sim", "policy", "planners", "evaluation", "learn", "experiments", "app")
TOP = len(LAYERS)  # the package root and wrappers.py
MAX_FUNCTION_LINES = 100


def module_name(path: Path, src: Path = SRC) -> str:
    parts = list(path.relative_to(src).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer_of(module: str) -> int:
    parts = module.split(".")
    if len(parts) == 1 or parts[1] == "wrappers":
        return TOP
    return LAYERS.index(parts[1]) if parts[1] in LAYERS else TOP


def imports_of(source: str, module: str, is_package: bool) -> list[tuple[str, list[str]]]:
    """(imported module, names) for every parafoil_rl import in `source`, lazy ones included."""
    package = module if is_package else module.rpartition(".")[0]
    out = []
    for node in _walk_outside_main(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names if a.name.split(".")[0] == "parafoil_rl"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] == "parafoil_rl":
                out.append((target, [a.name for a in node.names]))
    return out


def _is_main_guard(node: ast.AST) -> bool:
    return (
        isinstance(node, ast.If)
        and isinstance(node.test, ast.Compare)
        and isinstance(node.test.left, ast.Name)
        and node.test.left.id == "__name__"
        and any(isinstance(c, ast.Constant) and c.value == "__main__" for c in node.test.comparators)
    )


def _walk_outside_main(tree: ast.AST):
    """ast.walk, less the `if __name__ == "__main__":` blocks (a script's entry point is the top)."""
    todo = [tree]
    while todo:
        node = todo.pop()
        yield node
        todo += [c for c in ast.iter_child_nodes(node) if not _is_main_guard(c)]


def violations(sources: dict[str, str], packages: set[str], modules: set[str]) -> list[str]:
    """Upward imports and private names imported across modules, in `sources` (module -> text)."""
    found = []
    for module, text in sources.items():
        here = layer_of(module)
        for target, names in imports_of(text, module, module in packages):
            for name in names or [""]:
                full = f"{target}.{name}" if name and f"{target}.{name}" in modules else target
                if full == "parafoil_rl" and name == "__version__":
                    continue  # package metadata
                if layer_of(full) > here:
                    found.append(f"{module} ({_layer_name(here)}) imports {full} ({_layer_name(layer_of(full))})")
                if name.startswith("_") and not name.startswith("__"):
                    found.append(f"{module} imports the private name {name} from {target}")
    return found


def _layer_name(i: int) -> str:
    return LAYERS[i] if i < TOP else "top"


def private_attributes(sources: dict[str, str], modules: set[str], packages: set[str]) -> list[str]:
    """`module._name` where `module` is another parafoil_rl module bound by an import."""
    found = []
    for module, text in sources.items():
        tree = ast.parse(text)
        bound = {}
        for target, names in imports_of(text, module, module in packages):
            for name in names:
                if f"{target}.{name}" in modules:
                    bound[name] = f"{target}.{name}"
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                for a in node.names:
                    if a.asname and a.name in bound:
                        bound[a.asname] = bound[a.name]
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in bound
                and node.attr.startswith("_")
                and not node.attr.startswith("__")
                and bound[node.value.id] != module
            ):
                found.append(f"{module} uses {bound[node.value.id]}.{node.attr}")
    return found


def package_sources(src: Path = SRC) -> tuple[dict[str, str], set[str], set[str]]:
    files = sorted((src / "parafoil_rl").rglob("*.py"))
    sources = {module_name(f, src): f.read_text() for f in files}
    packages = {module_name(f, src) for f in files if f.name == "__init__.py"}
    return sources, packages, set(sources)


def test_no_import_runs_up_the_layers_and_no_private_name_crosses_a_module():
    sources, packages, modules = package_sources()
    assert {m.split(".")[1] for m in modules if "." in m} - {"wrappers"} <= set(LAYERS) | {"zoo"}
    found = violations(sources, packages, modules) + private_attributes(sources, modules, packages)
    assert not found, "\n".join(found)


def test_no_package_cycle():
    sources, packages, modules = package_sources()
    edges: dict[str, set[str]] = {}
    for module, text in sources.items():
        for target, _ in imports_of(text, module, module in packages):
            a, b = ".".join(module.split(".")[:2]), ".".join(target.split(".")[:2])
            if a != b and b != "parafoil_rl":
                edges.setdefault(a, set()).add(b)

    def reaches(start: str, goal: str, seen: set[str]) -> bool:
        return any(n == goal or (n not in seen and reaches(n, goal, seen | {n})) for n in edges.get(start, ()))

    cycles = sorted(p for p in edges if reaches(p, p, {p}))
    assert not cycles, f"package cycles through {cycles}"


def test_a_deliberate_upward_import_is_caught():
    bad = {
        "parafoil_rl.sim.gym_env": "def render():\n    from parafoil_rl.app.plots import draw_scenario\n",
        "parafoil_rl.app.plots": "def draw_scenario(): ...\n",
        "parafoil_rl.learn.loop": "from parafoil_rl.sim.scenario import _fail\n",
    }
    found = violations(bad, set(), set(bad) | {"parafoil_rl.sim.scenario"})
    assert "parafoil_rl.sim.gym_env (sim) imports parafoil_rl.app.plots (app)" in found
    assert "parafoil_rl.learn.loop imports the private name _fail from parafoil_rl.sim.scenario" in found
    attr = {"parafoil_rl.app.x": "from parafoil_rl.evaluation import metrics\nmetrics._fmt(1)\n"}
    assert private_attributes(attr, {"parafoil_rl.evaluation.metrics", *attr}, set()) == [
        "parafoil_rl.app.x uses parafoil_rl.evaluation.metrics._fmt"
    ]


@pytest.mark.parametrize("path", sorted((SRC / "parafoil_rl").rglob("*.py")), ids=lambda p: p.name)
def test_no_function_over_100_lines(path):
    long = [
        f"{n.name} ({n.end_lineno - n.lineno + 1} lines)"
        for n in ast.walk(ast.parse(path.read_text()))
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.end_lineno - n.lineno + 1 > MAX_FUNCTION_LINES
    ]
    assert not long, f"{path.relative_to(SRC)}: {', '.join(long)}"
