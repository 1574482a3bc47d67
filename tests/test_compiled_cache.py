"""numba's cache of the package's compiled functions follows the sources they call."""

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import apam_gym
from apam_gym.compiled_cache import COMPILED_DEPENDENCIES, clear_stale_caches

PACKAGE = Path(apam_gym.__file__).parent


def _calls_into_other_modules(source: str) -> set[str]:
    """The package modules whose names the ``njit`` functions of a module's source use:
    functions imported from them (``from apam_gym.substep import member_forces``) or the
    modules themselves (``from apam_gym import chipmunk``)."""
    tree = ast.parse(source)
    origin = {}
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and node.module == "apam_gym":
            origin.update({alias.asname or alias.name: alias.name for alias in node.names})
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("apam_gym."):
            origin.update({alias.asname or alias.name: node.module.split(".")[1] for alias in node.names})
    used = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef) and any("njit" in ast.unparse(d) for d in node.decorator_list):
            used |= {origin[n.id] for n in ast.walk(node) if isinstance(n, ast.Name) and n.id in origin}
    return used


def test_compiled_dependencies_name_every_module_a_compiled_function_calls_into():
    """``COMPILED_DEPENDENCIES`` lists, for every module, each package module its compiled
    functions reach, directly or through another module's compiled functions: a call added
    without its entry would leave a stale cache in place."""
    direct = {path.stem: _calls_into_other_modules(path.read_text()) for path in PACKAGE.glob("*.py")}
    assert direct["batch_world"] >= {"substep", "chipmunk"}  # the scan sees the calls it must see

    def reach(module: str) -> set[str]:
        found, todo = set(), list(direct[module])
        while todo:
            other = todo.pop()
            if other not in found:
                found.add(other)
                todo += direct[other]
        return found

    expected = {module: reach(module) for module in direct if reach(module)}
    assert {module: set(needed) for module, needed in COMPILED_DEPENDENCIES.items()} == expected


def test_a_changed_dependency_deletes_its_dependents_caches(tmp_path):
    """A module's cache files are deleted when a module it depends on changes, or when
    there is no record of what they were compiled from; they stay while nothing changed,
    and the changed module's own cache is left to numba."""
    (tmp_path / "caller.py").write_text("def f(): pass\n")
    (tmp_path / "callee.py").write_text("def g(): return 1\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    dependencies = {"caller": ("callee",)}

    def write_caches():
        for name in ("caller.f-1.py311.nbi", "caller.f-1.py311.nbc", "callee.g-1.py311.nbi", "callee.g-1.py311.nbc"):
            (cache / name).write_bytes(b"compiled")

    def caches(module):
        return sorted(path.name for path in cache.glob(f"{module}.*.nb?"))

    write_caches()
    assert clear_stale_caches(tmp_path, dependencies) == ["caller"]  # no record: from an unknown source
    assert caches("caller") == [] and len(caches("callee")) == 2
    write_caches()
    assert clear_stale_caches(tmp_path, dependencies) == []
    assert len(caches("caller")) == 2
    (tmp_path / "callee.py").write_text("def g(): return 2\n")
    assert clear_stale_caches(tmp_path, dependencies) == ["caller"]
    assert caches("caller") == [] and len(caches("callee")) == 2
    write_caches()
    assert clear_stale_caches(tmp_path, dependencies) == []
    assert len(caches("caller")) == 2


def test_importing_the_package_deletes_stale_caches(tmp_path):
    """``import apam_gym`` runs the check on its own directory: in a copy of the package
    whose batch_world cache was recorded against another substep.py, the import deletes
    that cache and records the sources as they are."""
    copy = tmp_path / "apam_gym"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    (copy / "__pycache__").mkdir()
    stale = copy / "__pycache__" / "batch_world._substeps-1.py311.nbi"
    stale.write_bytes(b"compiled against another substep.py")
    (copy / "__pycache__" / "batch_world.dependencies").write_text("another digest")
    subprocess.run([sys.executable, "-c", "import apam_gym"], cwd=tmp_path, check=True,
                   env={**os.environ, "PYTHONPATH": str(tmp_path)})
    assert not stale.exists()
    assert clear_stale_caches(copy) == []  # every record now matches the sources
