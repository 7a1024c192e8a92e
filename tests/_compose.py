"""The one way tests (and benchmarks) get a run config: compose the package's real Hydra configs.

``compose("agent=egp_full", "seed=11")`` is what ``soarbench train agent=egp_full seed=11`` would
run: the primary config ``conf/config.yaml`` with its groups, merged onto the typed schema, with
the same override grammar. A test therefore follows the shipped YAML instead of restating agent
fields, and a YAML that drifts from the schema fails here as it would in ``soarbench train``.
Also a pytest fixture (``compose`` in ``tests/conftest.py``) for tests that prefer one.
"""

from __future__ import annotations

import copy
import functools

from soarbench.config import CONF_DIR, RunConfig, as_run_config, register_configs

PRIMARY_CONFIG = "config"  # conf/config.yaml


@functools.lru_cache(maxsize=256)
def _composed(overrides: tuple[str, ...]) -> RunConfig:
    """The resolved config (cached: composing takes tens of milliseconds, a copy microseconds)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    register_configs()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        return as_run_config(hydra_compose(PRIMARY_CONFIG, overrides=list(overrides)))


def compose(*overrides: str) -> RunConfig:
    """A fresh ``RunConfig`` of the shipped configs with Hydra ``overrides`` applied.

    Each call returns a new object (a deep copy), so a test may change fields of its config.
    """
    return copy.deepcopy(_composed(tuple(overrides)))
