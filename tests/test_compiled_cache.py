"""numba's cache of the package's compiled functions follows the sources they call."""

import ast
import importlib
import os
import shutil
import subprocess
import sys
import types
from pathlib import Path

from numba.core.dispatcher import Dispatcher

import apam_gym
from apam_gym.compiled_cache import COMPILED_DEPENDENCIES, clear_stale_caches

PACKAGE = Path(apam_gym.__file__).parent


def _relative(name: str) -> str:
    """A package module's dotted path inside the package (``apam_gym.sim.world`` -> ``sim.world``)."""
    return name.removeprefix("apam_gym.")


def _imported_names(source: str, module: str) -> dict[str, str]:
    """Name -> the package module it was imported from, for every ``from`` import of a
    package module's names in a module's source (absolute or relative); a name that is a
    module itself is told by its value (``_uses``)."""
    names = {}
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            base = module.rpartition(".")[0] if node.level else ""
            path = ".".join(part for part in (base, node.module or "") if part) if node.level else node.module or ""
            if node.level:
                path = "apam_gym." + path
            if path.startswith("apam_gym."):
                names.update({alias.asname or alias.name: _relative(path) for alias in node.names})
    names.pop(module, None)
    return names


def _code_names(code: types.CodeType) -> set[str]:
    """The global and attribute names a function's code (and the code nested in it) reads."""
    names = set(code.co_names)
    for constant in code.co_consts:
        if isinstance(constant, types.CodeType):
            names |= _code_names(constant)
    return names


def _uses(module: types.ModuleType) -> set[str]:
    """The other package modules whose compiled functions or values the compiled
    functions (numba dispatchers) defined in ``module`` read: a dispatcher or a package
    module found under one of their names, or a name imported from another package
    module. (A module-level value computed from another module's, such as
    ``CAP = log(task.CEILING)``, is not traced.)"""
    stem = _relative(module.__name__)
    imported = _imported_names(Path(module.__file__).read_text(), stem)
    used = set()
    for dispatcher in vars(module).values():
        if not (isinstance(dispatcher, Dispatcher) and dispatcher.py_func.__module__ == module.__name__):
            continue
        for name in _code_names(dispatcher.py_func.__code__):
            value = vars(module).get(name)
            if isinstance(value, types.ModuleType) and value.__name__.startswith("apam_gym."):
                used.add(_relative(value.__name__))
            elif isinstance(value, Dispatcher) and value.py_func.__module__ != module.__name__:
                used.add(_relative(value.py_func.__module__))
            elif name in imported:
                used.add(imported[name])
    return used - {stem}


def test_compiled_dependencies_name_every_module_a_compiled_function_calls_into():
    """``COMPILED_DEPENDENCIES`` lists, for every module, each package module whose
    compiled functions or values its compiled functions reach, directly or through
    another module's compiled functions: a call added without its entry would leave a
    stale cache in place. Read off every numba dispatcher of the package, whatever the
    decorator (``njit``, ``jit``, a call of either) or the import's form."""
    sources = [path for path in PACKAGE.rglob("*.py") if "numba" in path.read_text()]
    modules = [".".join(path.relative_to(PACKAGE).with_suffix("").parts) for path in sources]
    direct = {module: _uses(importlib.import_module(f"apam_gym.{module}")) for module in modules}
    # the scan sees the calls it must see
    assert direct["sim.substep_loop"] >= {"sim.substep_kernels", "sim.chipmunk.layout", "sim.joint_table"}
    assert _imported_names("from .substep_kernels import f\nfrom apam_gym.task.tracking import g\n",
                           "sim.x") == {"f": "sim.substep_kernels", "g": "task.tracking"}

    def reach(module: str) -> set[str]:
        found, todo = set(), list(direct.get(module, ()))
        while todo:
            other = todo.pop()
            if other not in found:
                found.add(other)
                todo += direct.get(other, ())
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
    whose sim/substep_loop cache was recorded against another substep_kernels.py, the
    import deletes that cache and records the sources as they are."""
    copy = tmp_path / "apam_gym"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    cache = copy / "sim" / "__pycache__"
    cache.mkdir()
    stale = cache / "substep_loop._substeps-1.py311.nbi"
    stale.write_bytes(b"compiled against another substep_kernels.py")
    (cache / "substep_loop.dependencies").write_text("another digest")
    subprocess.run([sys.executable, "-c", "import apam_gym"], cwd=tmp_path, check=True,
                   env={**os.environ, "PYTHONPATH": str(tmp_path)})
    assert not stale.exists()
    assert clear_stale_caches(copy) == []  # every record now matches the sources
