"""Who a run is and where it came from: config hash, group hash, run id, commit and versions.

A run is known by its config hash: SHA-256 of the config that decides what it computes
(``config.hashed_dict``: the resolved config without the runtime keys, and without fields added
later while they hold their neutral value). ``run_id`` is its first 12 hex digits. The group hash
also leaves out ``seed``: the trials of one configuration share it.
"""

from __future__ import annotations

import functools
import hashlib
import json
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

from soarbench.config import as_run_config, hashed_dict

RUN_ID_DIGITS = 12


def config_dict(cfg: Any) -> dict[str, Any]:
    """The resolved config as plain data, without the ``hydra`` node."""
    from omegaconf import OmegaConf

    c = as_run_config(cfg)
    data = OmegaConf.to_container(OmegaConf.structured(c), resolve=True)
    assert isinstance(data, dict)
    return data  # type: ignore[return-value]  # a structured config's keys are str


def _digest(data: dict[str, Any]) -> str:
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


def config_hash(cfg: Any) -> str:
    """SHA-256 of the config that decides what a run computes (``config.hashed_dict``)."""
    return _digest(hashed_dict(cfg))


def seed_hashes(cfg: Any, seeds: list[int]) -> list[str]:
    """:func:`config_hash` of ``cfg`` with each of ``seeds`` in turn, the config read once (the
    seed is a plain top-level value of the hashed data, so only it changes)."""
    data = hashed_dict(cfg)
    out = []
    for seed in seeds:
        data["seed"] = seed
        out.append(_digest(data))
    return out


def group_hash(cfg: Any) -> str:
    """Like :func:`config_hash` without the seed: every trial of one configuration shares it."""
    return _digest({k: v for k, v in hashed_dict(cfg).items() if k != "seed"})


def run_id_of(cfg_hash: str) -> str:
    return cfg_hash[:RUN_ID_DIGITS]


# the source tree holding the soarbench package (soarbench/store/identity.py -> its root)
_SOURCE_ROOT = Path(__file__).resolve().parents[2]


@functools.cache
def git_commit() -> tuple[str | None, bool | None]:
    """(commit, dirty) of the source tree holding this package, or (None, None) outside git.

    Read once per process: a reused launcher worker keeps running the code it imported, so a
    commit made later must not be recorded for the runs it goes on to start.
    """
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=_SOURCE_ROOT,
                                capture_output=True, text=True, timeout=10,
                                check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=_SOURCE_ROOT, capture_output=True, text=True,
                               timeout=10).stdout
        return commit, bool(dirty.strip())
    except (OSError, subprocess.SubprocessError):
        return None, None


def git_commit_text() -> str:
    """:func:`git_commit` as one word: the commit, ``+dirty`` when the work tree differs."""
    commit, dirty = git_commit()
    return (commit or "unknown") + ("+dirty" if dirty else "")


def package_versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0]}
    # numba compiles the physics; torch and stable-baselines3 decide a deep-RL run's values
    # (absent ones are left out)
    for name in ("soarbench", "numpy", "scipy", "numba", "pandas", "pyarrow", "hydra-core",
                 "omegaconf", "gymnasium", "hydra-joblib-launcher", "hydra-submitit-launcher",
                 "torch", "stable-baselines3"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out
