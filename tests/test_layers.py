"""The package's layers import only downward (read with ast, every import including those inside
functions): each first-level part of ``calib`` imports only from the parts before it in
:data:`LAYERS`, and nothing in the package imports a deprecated path."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import calib

PACKAGE = Path(calib.__file__).parent
#: the first-level parts, each importing only from those before it (README, "Layout")
LAYERS = ["exceptions", "_util", "robot", "model", "data", "result", "simulation", "calibration", "identification",
          "verification", "compensation", "ros", "planning", "report", "cli"]
#: the earlier flat layout's paths, kept for users only
DEPRECATED = {"measurements", "export", "plan"}


def _imports(text: str, module: tuple[str, ...]) -> list[tuple[int, str]]:
    """(line, first-level part) of every calib module that the source ``text`` of the module at
    ``module`` (its path under calib/, e.g. ``("model", "evaluator")``) imports."""
    package = module[:-1]
    out = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(package[: len(package) - (node.level - 1)])
                target = base + (node.module.split(".") if node.module else [])
                if not target:  # from . import x (at calib's top): x is the part
                    out += [(node.lineno, a.name) for a in node.names]
                else:
                    out.append((node.lineno, target[0]))
            elif node.module and node.module.split(".")[0] == "calib":
                parts = node.module.split(".")[1:]
                out += [(node.lineno, parts[0])] if parts else [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name.split(".")[1]) for a in node.names if a.name.startswith("calib.")]
    return [(line, part) for line, part in out if part != "__version__"]


def _modules() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if p.name != "__init__.py" or p.parent != PACKAGE)


def _part(path: Path) -> str:
    return path.relative_to(PACKAGE).with_suffix("").parts[0]


def test_every_first_level_part_has_a_layer():
    parts = {_part(p) for p in _modules()}
    assert parts == set(LAYERS) | DEPRECATED


@pytest.mark.parametrize("path", [p for p in _modules() if _part(p) not in DEPRECATED],
                         ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_go_only_downward(path):
    mine = LAYERS.index(_part(path))
    for line, part in _imports(path.read_text(), path.relative_to(PACKAGE).with_suffix("").parts):
        assert part not in DEPRECATED, f"{path.name}:{line} imports the deprecated calib.{part}"
        assert part in LAYERS, f"{path.name}:{line} imports calib.{part}, which has no layer"
        assert LAYERS.index(part) <= mine, (f"{path.relative_to(PACKAGE)}:{line} imports calib.{part}, a later "
                                            f"layer than {_part(path)}")


def test_the_check_sees_every_kind_of_import():
    """The reading of imports the test above relies on finds relative, absolute and function-level
    imports (so that it cannot pass by seeing nothing): a model module importing the report and the
    command line would fail it."""
    text = ("from ..report.text import length\nfrom . import layout\nimport calib.data.npz\n\n"
            "def f():\n    from calib.cli import main\n    from ..robot import Robot\n")
    assert sorted(part for _, part in _imports(text, ("model", "evaluator"))) == ["cli", "data", "model", "report",
                                                                                 "robot"]
