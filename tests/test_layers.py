"""The import graph of DESIGN.md as a contract: data flows one way, no layer imports one
above it, no module-level import cycle, no module over 500 lines, no plotting backend chosen
by an import.

Every `import slipcli...` in the package (module level or inside a function) is checked
against the layer table, so a backwards arrow fails here instead of in review.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "slipcli"

# module prefix -> layer (the longest matching prefix wins)
LAYERS = {
    "slipcli": "base",  # slipcli/__init__.py (__version__)
    "slipcli.errors": "base",
    "slipcli.data": "base",
    "slipcli.robot": "base",
    "slipcli.robot_yaml": "base",
    "slipcli.robot_schema": "base",
    "slipcli.robot_checks": "base",
    "slipcli.estimation.methods": "base",
    "slipcli.sim.names": "base",
    "slipcli.logs": "readers",
    "slipcli.estimation": "estimator",
    "slipcli.evaluation": "evaluation",
    "slipcli.report": "output",
    "slipcli.sim": "simulator",
    "slipcli.pipeline": "commands",
    "slipcli.batch": "commands",
    "slipcli.workers": "commands",
    "slipcli.cli": "cli",
    "slipcli.__main__": "cli",
}
ALLOWED = {
    "base": {"base"},
    "readers": {"base", "readers"},
    "estimator": {"base", "estimator"},
    "evaluation": {"base", "estimator", "evaluation"},
    "output": {"base", "estimator", "output"},
    "simulator": {"base", "simulator", "estimator.compiled"},
    "commands": {"base", "readers", "estimator", "evaluation", "output", "simulator", "commands"},
    "cli": {"base", "commands", "readers", "output", "cli"},
}
# Imports that run against the layers on purpose, as (module, target) pairs: none.
EXCEPTIONS: set[tuple[str, str]] = set()


def _layer(module: str) -> str:
    best = max((p for p in LAYERS if module == p or module.startswith(p + ".")), key=len)
    return LAYERS[best]


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "slipcli":  # from slipcli import X: X may be a module
                found |= {f"slipcli.{a.name}" if a.name != "__version__" else "slipcli"
                          for a in node.names}  # fmt: skip
            elif node.module.startswith("slipcli"):
                found.add(node.module)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("slipcli")}
    return found


def test_no_import_runs_against_the_layers():
    wrong = []
    for path in sorted(PACKAGE.rglob("*.py")):
        module = _module_name(path)
        mine = _layer(module)
        for target in _imports(path):
            theirs = _layer(target)
            ok = theirs in ALLOWED[mine] or (
                "estimator.compiled" in ALLOWED[mine] and target == "slipcli.estimation.compiled"
            )
            if not ok and (module, target) not in EXCEPTIONS:
                wrong.append(f"{module} ({mine}) imports {target} ({theirs})")
    assert not wrong, "\n".join(wrong)


def test_the_checker_catches_a_backwards_arrow(tmp_path):
    """An estimator module importing a reader must be reported (the check can fail)."""
    path = PACKAGE / "estimation" / "dfo.py"
    fake = tmp_path / "dfo.py"
    fake.write_text(path.read_text(encoding="utf-8") + "\nfrom slipcli.logs import open_log\n")
    assert "slipcli.logs" in _imports(fake)
    assert _layer("slipcli.logs") not in ALLOWED[_layer("slipcli.estimation.dfo")]


MAX_LINES = 500  # issue 18: one job per module


def _module_level_imports(path: Path) -> set[str]:
    """slipcli modules imported when `path` is imported: its top-level statements (also inside
    a top-level try/if), not imports inside functions nor under `if TYPE_CHECKING:`. A
    `from slipcli.pkg import name` counts as slipcli.pkg.name when that is a module."""
    found: set[str] = set()

    def visit(statements: list[ast.stmt]) -> None:
        for node in statements:
            if isinstance(node, ast.If):
                if "TYPE_CHECKING" not in ast.unparse(node.test):
                    visit(node.body)
                visit(node.orelse)
            elif isinstance(node, ast.Try):
                for block in (
                    node.body,
                    node.orelse,
                    node.finalbody,
                    *(h.body for h in node.handlers),
                ):
                    visit(block)
            elif isinstance(node, ast.Import):
                found.update(a.name for a in node.names if a.name.startswith("slipcli"))
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("slipcli"):
                for alias in node.names:
                    sub = f"{node.module}.{alias.name}"
                    found.add(sub if _is_module(sub) else node.module)

    visit(ast.parse(path.read_text(encoding="utf-8")).body)
    return found


def _is_module(name: str) -> bool:
    relative = Path(*name.split(".")[1:])
    return (PACKAGE / relative).with_suffix(".py").is_file() or (PACKAGE / relative).is_dir()


def _cycle(graph: dict[str, set[str]]) -> list[str]:
    """One import cycle of `graph` (module -> modules it imports), or []."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(module: str) -> list[str]:
        state[module] = 1
        path.append(module)
        for target in sorted(graph.get(module, ())):
            if state.get(target) == 1:
                return path[path.index(target) :] + [target]
            if target not in state and (found := visit(target)):
                return found
        path.pop()
        state[module] = 2
        return []

    for module in sorted(graph):
        if module not in state and (found := visit(module)):
            return found
    return []


def test_no_module_level_import_cycle():
    graph = {_module_name(p): _module_level_imports(p) for p in PACKAGE.rglob("*.py")}
    cycle = _cycle(graph)
    assert not cycle, " -> ".join(cycle)


def test_the_cycle_check_can_fail():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) == []
    checks = PACKAGE / "robot_checks.py"  # imports robot only for types: no cycle
    assert "slipcli.robot" not in _module_level_imports(checks)


def test_no_module_over_500_lines():
    long = {
        _module_name(p): n
        for p in PACKAGE.rglob("*.py")
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES
    }
    assert not long, f"split these by job (DESIGN.md): {long}"


def test_importing_slipcli_chooses_no_plotting_backend():
    """The plots draw on their own Agg figures; pyplot (and with it a backend) is never
    imported, so a user's matplotlib session is untouched."""
    modules = sorted(_module_name(p) for p in PACKAGE.rglob("*.py") if p.name != "__main__.py")
    code = (
        "import importlib, sys\n"
        f"for m in {modules!r}: importlib.import_module(m)\n"
        "assert 'matplotlib.figure' in sys.modules, 'the check would pass vacuously'\n"
        "print('matplotlib.pyplot' in sys.modules)\n"
    )
    env_python = [sys.executable, "-c", code]
    out = subprocess.run(env_python, capture_output=True, text=True, cwd=PACKAGE.parent)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
