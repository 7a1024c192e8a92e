"""Golden trajectories: short real runs whose logs are stored, so that any change of what a run
computes shows up as a failing test (tests/test_golden.py).

Each case has a fully pinned config ``<name>.yaml`` (every schema field, merged onto the schema, so
it does not follow the package defaults) and its logs ``<name>_steps.csv`` and
``<name>_episodes.csv``, written by ``python -m tests.golden.regenerate`` (see its docstring for
when that is legitimate). The code that flies, stores and compares them is ``trajectory.py``.
"""
