"""The import graph of DESIGN.md: data flows one way, no layer imports one above it.

Every `import slipcli...` in the package (module level or inside a function) is checked
against the layer table, so a backwards arrow fails here instead of in review.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "slipcli"

# module prefix -> layer (the longest matching prefix wins)
LAYERS = {
    "slipcli": "base",  # slipcli/__init__.py (__version__)
    "slipcli.errors": "base",
    "slipcli.data": "base",
    "slipcli.robot": "base",
    "slipcli.robot_yaml": "base",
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
