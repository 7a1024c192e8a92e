"""Golden trajectories: short real runs of pinned configs reproduce their stored logs.

A failure names the first place the run departs (column, row, episode and step, both values).
``q_value``, ``info_value`` and ``omega`` are compared to a relative tolerance of 1e-9, every other
stored column exactly (tests/golden/trajectory.py says why). Regenerate the stored logs only for
a change that is meant to alter what a run computes (tests/golden/regenerate.py says when).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from soarbench import store as st
from tests.golden import trajectory as gt


@pytest.mark.parametrize("name", gt.CASES)
def test_golden_run_reproduces_its_stored_logs(name, tmp_path):
    now = gt.fly(name, tmp_path)
    golden = gt.read_golden(name)
    for table in gt.TABLES:
        diff = gt.first_difference(golden[table], now[table])
        assert diff is None, (
            f"{name} {table} departs from {gt.log_path(name, table).name}: {diff} (stored on "
            f"{gt.stored_platform()}, flown on {gt.platform()}: where the two differ, look for "
            "a CPU-dispatched function first, tests/golden/trajectory.py)")


@pytest.mark.parametrize("name", gt.CASES)
def test_pinned_config_lists_every_schema_field(name):
    missing = gt.unpinned_fields(gt.config_path(name))
    assert missing == [], (f"{gt.config_path(name).name} leaves {missing} to the package "
                           "defaults: pin them with the values that keep the stored run")


@pytest.mark.parametrize("name", gt.CASES)
def test_pinned_config_keeps_the_config_hash_of_the_stored_run(name):
    """The run_id column is the config hash's prefix: the same resolved values, the same hash."""
    stored = set(gt.read_golden(name)["episodes"]["run_id"])
    assert stored == {st.run_id_of(st.config_hash(gt.pinned_config(name)))}


def test_unpinned_fields_finds_a_field_left_out(tmp_path):
    text = gt.config_path("egp_full").read_text()
    assert "  lam: 0.8\n" in text and "  w_core_mps: 3.0\n" in text
    cut = tmp_path / "cut.yaml"
    cut.write_text(text.replace("  lam: 0.8\n", "").replace("  w_core_mps: 3.0\n", ""))
    assert gt.unpinned_fields(cut) == ["agent.lam", "thermal.w_core_mps"]


def test_first_difference_reports_the_earliest_departure_with_both_values():
    golden = pd.DataFrame({"episode": [1, 1, 2], "step": [1, 2, 1], "action": [4, 0, 8],
                           "x_m": [1.0, 2.0, 3.0], "q_value": [100.0, np.nan, -5.0]})
    assert gt.first_difference(golden, golden.copy()) is None  # NaN equals NaN
    within = golden.assign(q_value=[100.0 * (1 + 5e-10), np.nan, -5.0])
    assert gt.first_difference(golden, within) is None  # a value column, inside rtol 1e-9
    beyond = golden.assign(q_value=[100.0 * (1 + 5e-9), np.nan, -5.0])
    assert gt.first_difference(golden, beyond) == (
        f"column 'q_value' (rtol 1e-09), row 0 (episode 1, step 1): golden 100.0, "
        f"now {100.0 * (1 + 5e-9)!r}")
    moved = golden.assign(x_m=[1.0, 2.0 + 1e-15, 3.0], action=[4, 0, 7])  # exact columns
    assert gt.first_difference(golden, moved) == (
        f"column 'x_m' (exact), row 1 (episode 1, step 2): golden 2.0, now {2.0 + 1e-15!r}; "
        "other columns that differ: action")
    assert gt.first_difference(golden, golden.iloc[:2]) == (
        "3 rows in golden, 2 now (the first 2 rows agree)")
    assert gt.first_difference(golden, golden.drop(columns="x_m")).startswith("columns differ")
    assert gt.first_difference(golden, golden.assign(n_new=7)) is None  # a column added after
    assert gt.first_difference(golden, golden[["episode", "step", "x_m", "action", "q_value"]]
                               ).startswith("columns differ")  # the stored order kept
    # run_id is left to the hash test
    assert gt.first_difference(golden.assign(run_id="a"), golden.assign(run_id="b")) is None


@pytest.mark.parametrize("name", gt.CASES)
def test_stored_logs_read_back_with_the_run_database_types(name):
    logs = gt.read_golden(name)
    steps = logs["steps"]
    assert steps["action"].dtype == np.int8 and steps["stall"].dtype == bool
    assert steps["termination"].iloc[0] == ""  # not NaN
    ends = steps.groupby("episode")["termination"].last()
    assert list(ends) == list(logs["episodes"]["termination"])
    assert len(steps) == logs["episodes"]["steps"].sum()
