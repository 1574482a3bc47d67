"""Size limits of apam_gym's code (issue 29): no module over 700 lines, no class over 450,
no function over 150 (nested functions and methods counted on their own too).

``python tests/test_sizes.py`` prints every violation, pending ones included.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "apam_gym"
MAX_MODULE_LINES = 700
MAX_CLASS_LINES = 450
MAX_FUNCTION_LINES = 150

# issue 29: being split. Modules (relative to the repository root) over a limit today; a
# violation in any other module fails the test, and so does an entry here that has none.
# Both are compiled kernels whose split into compiled helpers was measured and cost time
# (vector env at 256 triangles: member_forces split per truss, 41k to 98k env steps/s
# against 140k to 206k unsplit, inlined or not; split by phase, its damping one call per
# substep over every truss, 160k to 175k against 207k to 211k; apex_stiffnesses split,
# 213 to 243 us a call against 148 to 183 us; measured again after the adaptive integrator
# moved onto the engine, member_forces split into five per-truss helpers (the state read,
# the model tensions, the elongation accelerations, the damping, the forces) with the
# eigen-decomposition in a sixth, bit for bit the same trajectories: 55k env steps/s
# against 206k, 64k inlined ("always"), tower 3.5k to 3.9k against 7.0k, the calls'
# reference counting on every array argument), so they stay whole until a split that costs
# nothing is found.
PENDING = {
    "apam_gym/sim/apex_stiffness.py",
    "apam_gym/sim/substep_kernels.py",
}


def violations(package: Path = PACKAGE) -> dict[str, list[str]]:
    """Per module (path relative to the repository root), its size violations."""
    found: dict[str, list[str]] = {}
    for path in sorted(package.rglob("*.py")):
        source = path.read_text(encoding="utf-8")
        module = path.relative_to(package.parent).as_posix()
        mine = []
        lines = len(source.splitlines())
        if lines > MAX_MODULE_LINES:
            mine.append(f"{module}: module of {lines} lines > {MAX_MODULE_LINES}")
        for node in ast.walk(ast.parse(source, filename=str(path))):
            if isinstance(node, ast.ClassDef):
                kind, limit = "class", MAX_CLASS_LINES
            elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                kind, limit = "function", MAX_FUNCTION_LINES
            else:
                continue
            size = node.end_lineno - node.lineno + 1
            if size > limit:
                mine.append(f"{module}:{node.lineno}: {kind} {node.name} of {size} lines > {limit}")
        if mine:
            found[module] = mine
    return found


def test_no_module_class_or_function_over_its_limit():
    found = violations()
    new = [line for module, lines in found.items() if module not in PENDING for line in lines]
    assert not new, "over the size limits (split them):\n" + "\n".join(new)
    done = sorted(PENDING - set(found))
    assert not done, f"within the limits now: remove {done} from PENDING in tests/test_sizes.py"


def test_the_checker_sees_modules_classes_and_nested_functions(tmp_path):
    package = tmp_path / "pkg"
    package.mkdir()
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    (package / "big.py").write_text(
        "class A:\n    def f(self):\n        def g():\n" + body.replace("    x", "            x")
        + "\n" + "\n" * MAX_MODULE_LINES, encoding="utf-8")
    (package / "small.py").write_text("def f():\n    return 1\n", encoding="utf-8")
    found = violations(package)
    assert list(found) == ["pkg/big.py"]
    text = "\n".join(found["pkg/big.py"])
    assert "module of" in text and "function f of" in text and "function g of" in text
    assert "class A" not in text  # 153 lines: within the class limit


if __name__ == "__main__":
    for lines in violations().values():
        print("\n".join(lines))
