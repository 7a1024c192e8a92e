"""soarbench: resource-constrained RL for soaring gliders.

A reproduction of Chung, Lawrance & Sukkarieh, "Learning to soar" (IJRR 2015).

Importing the package registers the Gymnasium id ``soarbench/ThermalSoaring-v0`` with a lazy
entry point: ``gymnasium.make`` imports :mod:`soarbench.env` (and compiles the physics) only when
the env is made.
"""

import hashlib
import os
import shutil
import sys
import time
from pathlib import Path

__version__ = "0.1.0"

ENV_ID = "soarbench/ThermalSoaring-v0"
_STALE_CACHE_S = 86400.0  # an older code version's numba cache unused this long is removed
_OURS = "SOARBENCH_NUMBA_CACHE_DIR"  # the NUMBA_CACHE_DIR this package set (children inherit both)


def numba_cache_dir(package_root: Path, fallback_root: Path | None = None) -> Path:
    """Where numba keeps this code's compiled functions: ``numba-<hash>``, the hash of every
    module of the package that uses numba, in the package's ``__pycache__`` or, when that cannot
    be written (a read-only install), in ``fallback_root`` (default ``~/.cache/soarbench``).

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
    name = f"numba-{h.hexdigest()[:16]}"
    here = package_root / "__pycache__"
    if os.access(here if here.is_dir() else package_root, os.W_OK):
        return here / name
    return (fallback_root or Path.home() / ".cache" / "soarbench") / name


def _use_numba_cache_dir() -> None:
    """Point numba at :func:`numba_cache_dir` (unless NUMBA_CACHE_DIR was set by someone else),
    mark the folder used, and remove the folders of other versions unused for a day."""
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given and given != os.environ.get(_OURS):
        return  # the user's choice (a value we set, inherited from a parent, is recomputed)
    cache = numba_cache_dir(Path(__file__).resolve().parent)
    os.environ["NUMBA_CACHE_DIR"] = os.environ[_OURS] = str(cache)  # workers inherit both
    if "numba" in sys.modules:  # imported before us: its config is read per function
        sys.modules["numba"].config.CACHE_DIR = str(cache)
    if cache.is_dir():
        try:
            os.utime(cache)  # in use: the clean-up below in another version leaves it alone
        except OSError:
            pass
        return
    for old in cache.parent.glob("numba-*"):
        try:
            stale = time.time() - old.stat().st_mtime > _STALE_CACHE_S
        except OSError:
            continue  # removed meanwhile by another process
        if stale:
            shutil.rmtree(old, ignore_errors=True)  # another process's, or not ours: left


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
