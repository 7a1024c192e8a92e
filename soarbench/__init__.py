"""soarbench: resource-constrained RL for soaring gliders.

A reproduction of Chung, Lawrance & Sukkarieh, "Learning to soar" (IJRR 2015).

Importing the package registers the Gymnasium id ``soarbench/ThermalSoaring-v0`` with a lazy
entry point: ``gymnasium.make`` imports :mod:`soarbench.env` (and compiles the physics) only when
the env is made.
"""

__version__ = "0.1.0"

ENV_ID = "soarbench/ThermalSoaring-v0"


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


_register_env()
