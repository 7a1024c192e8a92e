"""soarbench compare: runs of two databases matched by config hash, logs compared by column."""

import shutil

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from soarbench import runner as rn
from soarbench import store as st
from soarbench.cli import app
from soarbench.compare import compare_run_dirs, first_difference
from tests._compose import compose


def test_first_difference_on_hand_frames():
    a = pd.DataFrame({"x": [1.0, np.nan, 3.0], "k": [1, 2, 3]})
    assert first_difference(a, a.copy()) == ""  # NaN equals NaN
    b = a.copy()
    b.loc[2, "k"] = 4
    assert first_difference(a, b) == "k at row 2: 3 against 4"
    c = a.copy()
    c.loc[1, "x"] = 0.0
    assert first_difference(a, c).startswith("x at row 1")
    assert first_difference(a, a.iloc[:2]) == "3 rows against 2"
    assert first_difference(a, a.assign(extra=1)) == ""  # only shared columns are compared


def _db(root, seeds):
    for seed in seeds:
        cfg = compose("agent=random", f"seed={seed}", f"runs_dir={root}",
                      "experiment.episodes=2", "experiment.max_steps=15")
        assert rn.run(cfg, root / f"run{seed}") == st.COMPLETED
    return root


@pytest.mark.slow
def test_two_databases_of_the_same_configs_compare_equal_until_a_value_changes(tmp_path):
    a = _db(tmp_path / "a", [0, 1])
    b = _db(tmp_path / "b", [1, 2])  # seed 1 is the one run they share
    df = compare_run_dirs(a, b)
    assert list(df.seed) == [1] and bool(df.equal.iloc[0]) and df.steps.iloc[0] > 0
    res = CliRunner().invoke(app, ["compare", str(a), str(b)])
    # seeds 0 and 2 are on one side only: listed, and the comparison is not a pass
    assert res.exit_code == 1 and "1 of 1 shared run(s) equal" in res.output
    ids = {seed: st.read_json(root / f"run{seed}" / "run.json")["run_id"]
           for root, seed in ((a, 0), (b, 2))}
    assert f"only in {a}: run {ids[0]}" in res.output
    assert f"only in {b}: run {ids[2]}" in res.output
    res = CliRunner().invoke(app, ["compare", str(a), str(a)])
    assert res.exit_code == 0 and "2 of 2 shared run(s) equal" in res.output
    # change one logged value of the shared run: the comparison names it and exits 1
    f = b / "run1" / "steps.parquet"
    s = pq.read_table(f).to_pandas()
    s.loc[3, "reward"] += 1e-9
    pq.write_table(pa.Table.from_pandas(s, schema=st.STEP_SCHEMA, preserve_index=False), f)
    df = compare_run_dirs(a, b)
    assert not df.equal.iloc[0] and df.first_difference.iloc[0].startswith("steps: reward at row 3")
    res = CliRunner().invoke(app, ["compare", str(a), str(b)])
    assert res.exit_code == 1 and "0 of 1 shared run(s) equal" in res.output
    # b holds the run twice, the changed copy and an unchanged one: whichever folder name sorts
    # first, the comparison is not made from one copy; it says the copies differ
    for name in ("zz", "aa"):
        shutil.copytree(a / "run1", b / name)
        df = compare_run_dirs(a, b)
        first, second = sorted([b / name, f.parent])
        assert not df.equal.iloc[0]
        assert df.first_difference.iloc[0] == (
            f"COMPLETED in 2 folders of one database whose step logs differ ({first}, "
            f"{second}): keep one (soarbench verify lists them)")
        shutil.rmtree(b / name)
    shutil.copytree(b / "run1", b / "zz")  # an equal copy: compared once, as before
    assert not compare_run_dirs(a, b).equal.iloc[0]
    assert compare_run_dirs(b, b).equal.all()


def test_compare_without_shared_runs_is_one_line_exit_2(tmp_path):
    a = _db(tmp_path / "a", [0])
    b = _db(tmp_path / "b", [1])
    res = CliRunner().invoke(app, ["compare", str(a), str(b)])
    assert res.exit_code == 2 and res.output.count("\n") == 1 and "no COMPLETED run" in res.output


def test_rtol_applies_to_the_value_columns_only():
    a = pd.DataFrame({"episode": [1, 1, 2], "step": [1, 2, 1], "action": [3, 4, 5],
                      "q_value": [10.0, np.nan, -2.0], "info_value": [0.0, 1.0, 2.0]})
    b = a.copy()
    b.loc[2, "q_value"] = -2.0 * (1 + 3e-10)
    assert first_difference(a, b).startswith("q_value at row 2 (episode 2, step 1)")
    assert first_difference(a, b, rtol=1e-9) == ""  # NaN still equals NaN
    d = first_difference(a, b, rtol=1e-10)
    assert d.startswith("q_value at row 2") and "relative difference 3.00e-10 > rtol 1e-10" in d
    c = a.copy()
    c.loc[1, "action"] = 6  # a trajectory column: exact whatever the tolerance
    assert first_difference(a, c, rtol=0.5) == "action at row 1 (episode 1, step 2): 4 against 6"
    e = a.copy()
    e.loc[0, "info_value"] = 1e-300  # against 0: relative difference 1, not within any rtol < 1
    assert first_difference(a, e, rtol=0.9).startswith("info_value at row 0")


def _set_step_value(run, col, row, value):
    f = run / "steps.parquet"
    s = pq.read_table(f).to_pandas()
    s.loc[row, col] = value
    pq.write_table(pa.Table.from_pandas(s, schema=st.STEP_SCHEMA, preserve_index=False), f)


def test_compare_rtol_option(tmp_path):
    a = _db(tmp_path / "a", [0])
    b = _db(tmp_path / "b", [0])
    _set_step_value(a / "run0", "q_value", 2, 7.0)
    _set_step_value(b / "run0", "q_value", 2, 7.0 + 7e-12)  # relative 1e-12
    res = CliRunner().invoke(app, ["compare", str(a), str(b)])
    assert res.exit_code == 1 and "q_value at row 2" in res.output and "7.0 against" in res.output
    res = CliRunner().invoke(app, ["compare", str(a), str(b), "--rtol", "1e-9"])
    assert res.exit_code == 0, res.output
    assert "1 of 1 shared run(s) equal" in res.output and "within rtol 1e-09" in res.output
    assert "1.0e-12" in res.output  # the largest relative difference of the value columns
    reward = float(pq.read_table(b / "run0" / "steps.parquet").column("reward")[4].as_py())
    _set_step_value(b / "run0", "reward", 4, reward + 1e-9)
    res = CliRunner().invoke(app, ["compare", str(a), str(b), "--rtol", "1e-9"])
    assert res.exit_code == 1 and "steps: reward at row 4" in res.output
    res = CliRunner().invoke(app, ["compare", str(a), str(b), "--rtol", "-1"])
    assert res.exit_code == 2 and res.output.count("\n") == 1 and "--rtol" in res.output


def test_a_log_that_does_not_read_back_is_a_difference_not_a_crash(tmp_path):
    a = _db(tmp_path / "a", [0])
    b = _db(tmp_path / "b", [0])
    f = b / "run0" / "steps.parquet"
    meta = pq.ParquetFile(f).metadata.row_group(0)
    reward = next(meta.column(i) for i in range(meta.num_columns)
                  if meta.column(i).path_in_schema == "reward")
    raw = bytearray(f.read_bytes())
    end = reward.data_page_offset + reward.total_compressed_size
    raw[end - 4] ^= 0xFF  # one flipped byte at the end of the reward column's data page
    f.write_bytes(bytes(raw))
    res = CliRunner().invoke(app, ["compare", str(a), str(b)])
    assert res.exit_code == 1, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)  # no crash
    assert "unreadable log" in res.output and "0 of 1 shared run(s) equal" in res.output
