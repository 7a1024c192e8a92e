"""soarbench: resource-constrained RL for soaring gliders.

A reproduction of Chung, Lawrance & Sukkarieh, "Learning to soar" (IJRR 2015).

Importing the package registers the Gymnasium id ``soarbench/ThermalSoaring-v0`` with a lazy
entry point: ``gymnasium.make`` imports :mod:`soarbench.env` (and compiles the physics) only when
the env is made.
"""

import hashlib
import os
import sys
import time
from pathlib import Path

__version__ = "0.1.0"

ENV_ID = "soarbench/ThermalSoaring-v0"
_STALE_CACHE_S = 3600.0  # an older code version's numba cache unused this long is removed


def numba_cache_dir(package_root: Path) -> Path:
    """Where numba keeps this code's compiled functions: ``__pycache__/numba-<hash>``, the hash
    of every module of the package that uses numba.

    numba checks a cached function against its own file only, but some compiled functions
    inline others from other modules (tables.py's rows call fastexp.py's exp, the glider's
    RK4 the thermal's wind): an edit to fastexp.py alone would leave its old machine code in
    the tables, silently. A folder per version of the compiled sources recompiles them all.
    """
    h = hashlib.sha256()
    for f in sorted(package_root.rglob("*.py")):
        text = f.read_bytes()
        if b"numba" in text:
            h.update(f.relative_to(package_root).as_posix().encode() + b"\0" + text)
    return package_root / "__pycache__" / f"numba-{h.hexdigest()[:16]}"


def _use_numba_cache_dir() -> None:
    """Point numba at :func:`numba_cache_dir` (unless NUMBA_CACHE_DIR is set) and remove the
    folders of other versions left unused for an hour (best effort)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    root = Path(__file__).resolve().parent
    cache = numba_cache_dir(root)
    os.environ["NUMBA_CACHE_DIR"] = str(cache)  # read when numba is imported; workers inherit it
    if "numba" in sys.modules:  # imported before us: its config is read per function
        sys.modules["numba"].config.CACHE_DIR = str(cache)
    if cache.is_dir():
        return
    for old in cache.parent.glob("numba-*"):
        try:
            if time.time() - old.stat().st_mtime > _STALE_CACHE_S:
                for f in sorted(old.rglob("*"), reverse=True):
                    f.rmdir() if f.is_dir() else f.unlink()
                old.rmdir()
        except OSError:
            pass  # another process's, or not ours to remove


def _register_env() -> None:
    try:
        import gymnasium
    except ImportError:  # the package's own CLI never needs it before building an env
        return
    if ENV_ID not in gymnasium.registry:
        from gymnasium.envs.registration import WrapperSpec

        # outside Gymnasium's TimeLimit: hands make(..., max_episode_steps=K) to the env's own cap
        cap = WrapperSpec("StepCapFromTimeLimit", "soarbench.env:StepCapFromTimeLimit", {})
        gymnasium.register(id=ENV_ID, entry_point="soarbench.env:SoaringEnv",
                           additional_wrappers=(cap,))


_use_numba_cache_dir()
_register_env()
