"""The kernels' sources (the model's, and the tests' own) keep to what every supported numba compiles
(pyproject: numba>=0.60)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _is_njit(decorator: ast.expr) -> bool:
    target = decorator.func if isinstance(decorator, ast.Call) else decorator
    return isinstance(target, ast.Name) and target.id == "njit"


def test_no_kernel_indexes_with_an_int_enum_member():
    # numba 0.61 (the armhf route's, docs/hardware.md) refuses `array[Param.VP]`
    # ("Unsupported array index type IntEnum"); the kernels use the plain ints of
    # snn.cells.PARAM and snn.kernels.WORK. Found on armhf, where it stopped the loop from compiling.
    # The tests' own kernels too: one in test_viability indexed with Param, and the suite failed on numba 0.60.
    sources = sorted([*(ROOT / "snn").rglob("*.py"), *(ROOT / "tests").rglob("*.py")])
    trees = {str(path.relative_to(ROOT)): ast.parse(path.read_text()) for path in sources}
    enums = {
        node.name
        for tree in trees.values()
        for node in ast.walk(tree)
        if isinstance(node, ast.ClassDef) and any(isinstance(b, ast.Name) and b.id == "IntEnum" for b in node.bases)
    }
    assert {"Param", "Work"} <= enums  # the search finds what it is for
    kernels, found = 0, []
    for name, tree in trees.items():
        for function in ast.walk(tree):
            if isinstance(function, ast.FunctionDef) and any(_is_njit(d) for d in function.decorator_list):
                kernels += 1
                found += [
                    f"{name}:{node.lineno} {function.name} uses {node.value.id}.{node.attr}"
                    for node in ast.walk(function)
                    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in enums
                ]
    assert kernels > 20
    advice = "kernels must index with snn.cells.PARAM / snn.kernels.WORK, not the IntEnum:\n"
    assert not found, advice + "\n".join(found)
