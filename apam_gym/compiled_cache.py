"""numba's on-disk cache of the package's compiled functions, kept in step with the
sources they were compiled from.

numba (``cache=True``) keys a cached function by its own source file alone: a function
that calls a compiled function of another module keeps the machine code of that callee
as it was when the cache was written, and a later edit of the callee's module goes
unnoticed (``sim.substep_loop._substeps`` would go on stepping with the old
``sim.substep_kernels.member_forces``). ``COMPILED_DEPENDENCIES`` names, per module, the other
modules whose compiled functions or values its own compiled functions use, directly or
through others (tests/test_compiled_cache.py checks it against the sources and the
compiled functions); ``clear_stale_caches``, run when the package is imported, deletes a
module's cache files when one of those modules changed since they were written, so that
numba compiles them anew.

What it does not see:

- a process that imported the package before the edit and compiles afterwards still
  compiles, and caches, what it imported: restart such a process (a notebook's kernel, a
  long run) after editing a compiled module;
- a cache outside ``__pycache__``: with ``NUMBA_CACHE_DIR`` set, numba keeps the cache
  there and the check does nothing; an installed package whose directory is not writable
  has its cache in numba's user-wide directory, but its sources change only by a
  reinstall, which gives every source file a new time stamp, and numba then drops every
  cached function itself.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping
from pathlib import Path

__all__ = ["COMPILED_DEPENDENCIES", "clear_stale_caches"]

# module -> the package modules whose compiled functions or values its compiled functions use
# (dotted paths inside the package: ``sim.batch_world`` is ``apam_gym/sim/batch_world.py``)
COMPILED_DEPENDENCIES: dict[str, tuple[str, ...]] = {
    "sim.apex_stiffness": ("sim.substep_kernels",),
    "sim.substep_loop": ("sim.chipmunk.layout", "sim.joint_table", "sim.substep_kernels"),
    "envs.observation": ("model.pneumatics",),
    "reports.speed": ("sim.chipmunk.layout", "sim.substep_kernels"),
    "sim.bending_world": ("sim.chipmunk.layout", "sim.substep_kernels"),
}
_STAMP_SUFFIX = ".dependencies"  # a module's stamp: the digest of its dependencies' sources


def _source(package: Path, module: str) -> Path:
    """The source file of ``module``, a dotted path inside ``package``."""
    return package.joinpath(*module.split(".")).with_suffix(".py")


def _digest(package: Path, modules: tuple[str, ...], sources: dict[str, bytes]) -> str:
    """The digest of ``modules``' sources, each read once into ``sources`` (several
    modules depend on the same one)."""
    digest = hashlib.sha256()
    for module in modules:
        if module not in sources:
            sources[module] = _source(package, module).read_bytes()
        digest.update(module.encode() + b"\0" + sources[module] + b"\0")
    return digest.hexdigest()


def clear_stale_caches(package: Path, dependencies: Mapping[str, tuple[str, ...]] = COMPILED_DEPENDENCIES
                       ) -> list[str]:
    """Delete the cache files (``__pycache__/<module>.*.nbi`` and ``.nbc``) of every module
    of ``package`` whose ``dependencies`` changed since they were written, or that has no
    record of them (a cache from before this check), and record the dependencies' digest
    for the cache numba writes next. Returns the modules whose caches it deleted.
    Without a writable ``__pycache__``, with ``NUMBA_CACHE_DIR`` set, or for a module
    whose dependencies' sources cannot be read (an install without them), it leaves the
    cache as it is (the module docstring): a failure here must not fail the import."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return []
    cleared, sources = [], {}
    for module, needed in dependencies.items():
        cache = _source(package, module).parent / "__pycache__"
        name = module.rpartition(".")[2]
        try:
            cache.mkdir(exist_ok=True)
        except OSError:
            continue
        stamp = cache / f"{name}{_STAMP_SUFFIX}"
        try:
            digest = _digest(package, needed, sources)
        except OSError:
            continue
        try:
            if stamp.read_text() == digest:
                continue
        except (OSError, ValueError):  # no record yet, or not one this wrote
            pass
        stale = [*cache.glob(f"{name}.*.nbi"), *cache.glob(f"{name}.*.nbc")]
        written = stamp.with_name(f"{stamp.name}.{os.getpid()}")
        try:
            for path in stale:
                path.unlink(missing_ok=True)
            written.write_text(digest)
            os.replace(written, stamp)  # (atomic: test workers import the package together)
        except OSError:
            continue
        finally:
            try:
                written.unlink(missing_ok=True)  # (gone once replaced)
            except OSError:
                pass
        if stale:
            cleared.append(module)
    return cleared
