"""Every tolerance of the loop's 3-D perception lives in a config, where it is named and documented.

A length in metres (a float literal between 1 um and 0.1) written into the code of the segment
locate, the cell view, the identity check, the camera registration, the depth fusion or the
observed judge is a threshold nobody can see or derive from the cell and the camera: this test
fails on it. Field defaults of a ``*Config`` dataclass are where such numbers go.
"""

import ast
from pathlib import Path

import pytest

import skillpoint

SRC = Path(skillpoint.__file__).parent
MODULES = (
    "perception/locate.py",
    "perception/cellview.py",
    "perception/identity.py",
    "perception/calibration.py",
    "perception/fusion.py",
    "skills/observed.py",
)


def literal_lengths(source: str) -> list[tuple[int, str, float]]:
    """(line, enclosing scope, value) of every metre-sized float literal outside a ``*Config`` class."""
    found = []

    def visit(node: ast.AST, scope: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.ClassDef | ast.FunctionDef):
                if isinstance(child, ast.ClassDef) and child.name.endswith("Config"):
                    for item in child.body:  # its fields may hold numbers; its methods may not
                        if isinstance(item, ast.FunctionDef):
                            visit(item, f"{child.name}.{item.name}")
                    continue
                visit(child, child.name)
            elif isinstance(child, ast.Constant) and type(child.value) is float:
                if 1e-6 < abs(child.value) < 0.1:
                    found.append((child.lineno, scope, child.value))
            else:
                visit(child, scope)

    visit(ast.parse(source), "<module>")
    return found


@pytest.mark.parametrize("module", MODULES)
def test_no_length_is_written_into_the_perceptions_code(module):
    found = literal_lengths((SRC / module).read_text(encoding="utf-8"))
    assert found == [], f"{module}: move these into a config field, named and documented: {found}"


def test_the_check_finds_a_literal_tolerance_outside_a_config():
    source = """
class SegmentConfig:
    raise_m: float = 0.003

    def widened(self):
        return self.raise_m + 0.001

TOL = 0.02

def judge(x):
    return x < 0.004 or x > 10.0
"""
    assert literal_lengths(source) == [
        (6, "SegmentConfig.widened", 0.001),
        (8, "<module>", 0.02),
        (11, "judge", 0.004),
    ]
