"""Fault injection: every file of a run, truncated, garbled, swapped in from another run or
duplicated, is found before anything reads or changes the run, and nothing is destroyed.

Two small real runs of one agent (seeds 0 and 1; the second is the "other run" swaps come from)
are made once, in-process, in two states: COMPLETED, and INTERRUPTED after 2 of 3 episodes.
Each case copies one, damages one file and checks:

- the deep check (``soarbench verify``) reports a problem, naming the file for every fault but a
  swap (a swapped file may be found through the file it disagrees with);
- the runner refuses it (``store.RunDamaged``) or, for a COMPLETED run whose fault only a whole
  read finds, skips it; in no case does it change a byte of the folder.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import time
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from soarbench import build
from soarbench import runner as rn
from soarbench import store as st
from soarbench.cli import app, expand_jobs, sweep_name

# In `make test` (about a minute), not in the 30-second fast tier.
pytestmark = pytest.mark.slow

cli = CliRunner()
ARGS = ["agent=epsilon_greedy", "experiment=quick", "experiment.episodes=3",
        "experiment.max_steps=12"]


def _cfg(seed: int, runs_dir: Path):
    (job,), _, _ = expand_jobs([*ARGS, f"seed={seed}", f"runs_dir={runs_dir}"])
    return job.cfg


def _interrupt_at_episode(k: int):
    real = build.make_agent

    def make_agent(cfg, lookahead):
        agent = real(cfg, lookahead)
        begin, calls = agent.begin_episode, [0]

        def begin_episode(obs, info):
            calls[0] += 1
            if calls[0] == k:
                raise KeyboardInterrupt  # as Ctrl-C at the start of episode k
            return begin(obs, info)

        agent.begin_episode = begin_episode
        return agent

    return make_agent


@pytest.fixture(scope="module")
def templates(tmp_path_factory) -> dict[tuple[str, int], Path]:
    """(state, seed) -> run folder; state "done" (COMPLETED) or "part" (2 of 3 episodes)."""
    root = tmp_path_factory.mktemp("faults")
    out = {}
    mp = pytest.MonkeyPatch()
    try:
        for seed in (0, 1):
            cfg = _cfg(seed, root)
            out["done", seed] = root / f"done{seed}"
            assert rn.run(cfg, out["done", seed]) == st.COMPLETED
            out["part", seed] = root / f"part{seed}"
            mp.setattr(build, "make_agent", _interrupt_at_episode(3))
            with pytest.raises(KeyboardInterrupt):
                rn.run(cfg, out["part", seed])
            mp.undo()
    finally:
        mp.undo()
    for key, path in out.items():
        state = st.check_run(path, deep=True)
        assert state.problems == [] and state.leftovers == [], (key, state.problems)
    assert st.read_json(out["part", 0] / "run.json")["status"] == st.INTERRUPTED
    return out


FILES = {
    "done": ["run.json", "episodes.parquet", "steps.parquet", "checkpoint/progress.json",
             "checkpoint/agent.json", "checkpoint/agent.npz"],
    "part": ["run.json", "episodes.parquet", "steps/episode_0001.parquet",
             "steps/episode_0002.parquet", "checkpoint/progress.json", "checkpoint/agent.json",
             "checkpoint/agent.npz"],
}
FAULTS = ("truncate", "garble", "swap", "duplicate")
CASES = [(state, name, fault) for state, names in FILES.items() for name in names
         for fault in FAULTS]
# faults only a whole read finds, in a COMPLETED run: train skips it (reads neither file whole;
# a swapped agent.npz is found by train too, from the CRC-32s in its zip directory)
SKIPPED_BY_TRAIN = {("done", "steps.parquet", "garble"),
                    ("done", "checkpoint/agent.npz", "garble")}


def _damage(f: Path, fault: str, other: Path) -> None:
    data = f.read_bytes()
    if fault == "truncate":
        f.write_bytes(data[: len(data) // 2])
    elif fault == "garble":  # 16 bytes inverted in the middle
        mid = len(data) // 2
        f.write_bytes(data[:mid] + bytes(b ^ 0xFF for b in data[mid:mid + 16]) + data[mid + 16:])
    elif fault == "swap":
        f.write_bytes(other.read_bytes())
    elif fault == "duplicate":
        if f.suffix == ".parquet":  # the rows written twice, as a doubled writer would
            df = pd.read_parquet(f)
            pd.concat([df, df]).to_parquet(f, index=False)
        else:
            f.write_bytes(data + data)


def _snapshot(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("state, name, fault", CASES, ids=[f"{s}-{n}-{f}" for s, n, f in CASES])
def test_a_damaged_file_is_found_and_nothing_is_destroyed(templates, tmp_path, state, name,
                                                          fault):
    run = tmp_path / "run"
    shutil.copytree(templates[state, 0], run)
    _damage(run / name, fault, templates[state, 1] / name)
    found = st.check_run(run, deep=True)
    assert found.broken, f"{name} {fault} not found"
    if fault != "swap":
        assert any(Path(name).name in p for p in found.problems), found.problems
    before = _snapshot(run)
    cfg = _cfg(0, tmp_path)
    if (state, name, fault) in SKIPPED_BY_TRAIN:
        assert rn.run(cfg, run) == st.COMPLETED
    else:
        with pytest.raises(st.RunDamaged, match="--force-run|another run|holds run"):
            rn.run(cfg, run)
    assert _snapshot(run) == before  # no log deleted, no record rewritten, lock released


@pytest.mark.parametrize("fault", ["truncate", "swap", "no record"])
def test_sweep_table_and_tune_refuse_a_damaged_run_in_one_line(templates, tmp_path, fault):
    """The readers of COMPLETED runs behind sweep-table and tune go through the checked loader,
    as the report does: a damaged run is one line and exit 2, never a traceback, a table that
    counts another run's rows, or a run left out without a word. Nothing is written."""
    db = tmp_path / "db"
    for seed in (0, 1):
        shutil.copytree(templates["done", seed], db / str(seed))
    ok = cli.invoke(app, ["sweep-table", str(db), "--by", "agent.name", "--episodes", "1..3"])
    assert ok.exit_code == 0 and "| 2 |" in ok.output.replace("  ", " "), ok.output
    if fault == "no record":
        (db / "0" / "run.json").unlink()
    else:
        _damage(db / "0" / "episodes.parquet", fault, db / "1" / "episodes.parquet")
    before = _snapshot(db)
    res = cli.invoke(app, ["sweep-table", str(db), "--by", "agent.name", "--episodes", "1..3",
                           "--out", str(tmp_path / "table.md")])
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(lines) == 1, res.output
    assert lines[0].startswith("error: 1 damaged run(s) under ") and str(db / "0") in lines[0]
    assert not (tmp_path / "table.md").exists()
    res = cli.invoke(app, ["tune", *ARGS, f"runs_dir={db}", "--coord", "agent.alpha=0.15",
                           "--seeds", "1000..1001", "--episodes", "2..3", "--dry-run"])
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output
    (last,) = [ln for ln in res.output.splitlines() if ln.startswith("error:")]
    assert last.startswith("error: 1 damaged run(s) under ") and str(db / "0") in last
    assert _snapshot(db) == before
    # and before any trial runs: none is trained (nothing written) ahead of the refusal
    res = cli.invoke(app, ["tune", *ARGS, f"runs_dir={db}", "--coord", "agent.alpha=0.15",
                           "--seeds", "1000..1001", "--episodes", "2..3",
                           "--out", str(tmp_path / "log.md")])
    assert res.exit_code == 2 and "damaged run(s)" in res.output, res.output
    assert _snapshot(db) == before and not (tmp_path / "log.md").exists()


PARQUET = [(state, name) for state, names in FILES.items() for name in names
           if name.endswith(".parquet")]


@pytest.mark.parametrize("state, name", PARQUET, ids=[f"{s}-{n}" for s, n in PARQUET])
def test_a_log_rewritten_as_valid_parquet_with_one_value_changed_is_found(templates, tmp_path,
                                                                          state, name):
    """The fault a Parquet read cannot see (every page CRC valid, the same rows): only the
    recorded SHA-256 tells. A garbled page header, whose min/max statistics no CRC covers, reads
    back the same way, which is how a 16-byte garble once went unseen."""
    run = tmp_path / "run"
    shutil.copytree(templates[state, 0], run)
    df = pd.read_parquet(run / name)
    col = "x_m" if "steps" in name else "total_reward"
    df.loc[df.index[-1], col] += 1.0  # one value of the last row
    st.write_parquet(pa.Table.from_pandas(df, preserve_index=False), run / name)
    assert len(pd.read_parquet(run / name)) == len(df)  # it reads back whole
    found = st.check_run(run, deep=True)
    assert any(f"{name}: garbled or replaced" in p for p in found.problems), found.problems
    before = _snapshot(run)
    if (state, name) == ("done", "steps.parquet"):  # train reads only its footer, then skips
        assert not st.check_run(run).broken
        assert rn.run(_cfg(0, tmp_path), run) == st.COMPLETED
    else:  # the files a resume builds on, and the small episode table, are always checked
        with pytest.raises(st.RunDamaged, match="SHA-256"):
            rn.run(_cfg(0, tmp_path), run)
    assert _snapshot(run) == before


def test_an_episode_table_ahead_of_its_checkpoint_must_start_with_the_checkpoints_rows(
        templates, tmp_path):
    """A kill after the episode table's rewrite, before the checkpoint, leaves one row more than
    the checkpoint marks done: the resume keeps the first rows, so they are checked against the
    checkpoint's rows hash; an edited row among them is refused, never laundered by the resume
    (which would record the edited table's hash as its own)."""
    run = tmp_path / "run"
    shutil.copytree(templates["part", 0], run)
    f = run / "episodes.parquet"
    df = pd.read_parquet(f)
    ahead = pd.concat([df, df.iloc[[-1]].assign(episode=len(df) + 1)], ignore_index=True)
    schema = st.EPISODE_SCHEMA  # as the runner writes it
    st.write_parquet(pa.Table.from_pandas(ahead, schema=schema, preserve_index=False), f)
    assert st.check_run(run, deep=True).problems == []  # a kill's leftover row alone: whole
    ahead.loc[0, "total_reward"] += 1000.0  # and episode 1 edited
    st.write_parquet(pa.Table.from_pandas(ahead, schema=schema, preserve_index=False), f)
    found = st.check_run(run, deep=True)
    assert found.problems == [f"{f}: garbled or replaced (the SHA-256 of its first 2 rows "
                              "differs from the one progress.json records)"], found.problems
    before = _snapshot(run)
    with pytest.raises(st.RunDamaged, match="SHA-256 of its first 2 rows"):
        rn.run(_cfg(0, tmp_path), run)
    assert _snapshot(run) == before


def test_a_table_rewritten_with_the_same_rows_in_other_bytes_still_resumes(templates, tmp_path):
    """A resume under another pyarrow version rewrites a truncated episode table with bytes
    other than the checkpoint recorded; a second kill before the next checkpoint must not make
    the run look damaged: the checkpoint keeps the rows' digest beside the bytes'."""
    import pyarrow.parquet as pq

    run = tmp_path / "run"
    shutil.copytree(templates["part", 0], run)
    f = run / st.EPISODES_FILE
    progress = st.read_json(run / "checkpoint" / "progress.json")
    assert isinstance(progress.get("episodes_rows_sha256"), str)
    pq.write_table(pq.read_table(f), f, compression="gzip")  # the same rows, other bytes
    assert f.read_bytes() != (templates["part", 0] / st.EPISODES_FILE).read_bytes()
    assert st.check_run(run, deep=True).problems == []
    assert rn.run(_cfg(0, tmp_path), run) == st.COMPLETED
    done = pd.read_parquet(templates["done", 0] / st.EPISODES_FILE)
    timing = [c for c in done.columns if c.endswith("_s") or c.endswith("_ms")]
    pd.testing.assert_frame_equal(pd.read_parquet(f).drop(columns=timing),
                                  done.drop(columns=timing))


def test_the_same_rows_with_an_extra_column_are_still_a_replaced_table(templates, tmp_path):
    """The rows digest vouches only for a table of exactly the schema's columns: one with an
    extra column (which a resume's append could not cast) is refused in the plan as before."""
    run = tmp_path / "run"
    shutil.copytree(templates["part", 0], run)
    f = run / st.EPISODES_FILE
    st.write_parquet(pa.Table.from_pandas(pd.read_parquet(f).assign(note="x"),
                                          preserve_index=False), f)
    found = st.check_run(run, deep=True)
    assert any("episodes.parquet: garbled or replaced" in p for p in found.problems)
    before = _snapshot(run)
    with pytest.raises(st.RunDamaged, match="SHA-256"):
        rn.run(_cfg(0, tmp_path), run)
    assert _snapshot(run) == before


def test_a_resume_under_another_pyarrow_killed_again_before_its_checkpoint_resumes(
        templates, tmp_path, monkeypatch):
    """The case itself: a kill left one episode row past the checkpoint; the resume truncates
    the table with another writer's bytes (here gzip, as another pyarrow version's), and is
    killed at once, before its next checkpoint. The run is not damaged and resumes."""
    import hashlib

    import pyarrow.parquet as pq

    from soarbench.store import rundir

    run = tmp_path / "run"
    shutil.copytree(templates["part", 0], run)
    f = run / st.EPISODES_FILE
    eps = pq.read_table(f)
    last = eps.slice(eps.num_rows - 1).to_pylist()[0] | {"episode": 3}
    ahead = pa.concat_tables([eps, pa.Table.from_pylist([last], schema=eps.schema)])
    st.write_parquet(ahead, f)  # the write of a process killed before its checkpoint
    assert st.check_run(run, deep=True).problems == []

    def other_writer(table, path):
        pq.write_table(table, path, compression="gzip", write_page_checksum=True)
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()

    monkeypatch.setattr(rundir, "write_parquet", other_writer)
    monkeypatch.setattr(build, "make_agent", _interrupt_at_episode(1))  # killed at once
    with pytest.raises(KeyboardInterrupt):
        rn.run(_cfg(0, tmp_path), run)
    monkeypatch.undo()
    assert len(pd.read_parquet(f)) == 2 and f.read_bytes() != (
        templates["part", 0] / st.EPISODES_FILE).read_bytes()
    assert st.check_run(run, deep=True).problems == []
    assert rn.run(_cfg(0, tmp_path), run) == st.COMPLETED


def test_a_checkpoint_of_another_seed_is_refused_before_any_change(templates, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(templates["part", 0], run)
    shutil.rmtree(run / "checkpoint")
    shutil.copytree(templates["part", 1] / "checkpoint", run / "checkpoint")
    state = st.check_run(run)  # the cheap check: progress.json alone tells
    other = st.read_json(templates["part", 1] / "run.json")["run_id"]
    assert any(f"checkpoint of run {other}" in p for p in state.problems), state.problems
    assert any("seed 1" in p for p in state.problems)
    before = _snapshot(run)
    with pytest.raises(st.RunDamaged):
        rn.run(_cfg(0, tmp_path), run)
    assert _snapshot(run) == before


def _strip_checksums(run: Path) -> None:
    """Rewrite the record and progress.json as a soarbench without checksums wrote them (and
    without checkpoint_s and code_history, which came after them)."""
    for f in (run / "run.json", run / "checkpoint" / "progress.json"):
        data = json.loads(f.read_text())
        for key in ("record_sha256", "arrays_bytes", "arrays_sha256", "arrays_crc32",
                    "meta_sha256", "checkpoint_s", "code_history",
                    "steps_sha256", "episodes_sha256"):
            data.pop(key, None)
        f.write_text(json.dumps(data))


def test_files_written_before_checksums_are_accepted_and_resume_exactly(templates, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(templates["part", 0], run)
    _strip_checksums(run)
    state = st.check_run(run, deep=True)
    assert state.problems == [] and state.episodes_done == 2
    assert st.plan_run(state, force=False).action is st.Action.RESUME
    assert rn.run(_cfg(0, tmp_path), run) == st.COMPLETED
    for table in ("steps.parquet", "episodes.parquet"):
        a, b = (pd.read_parquet(d / table).drop(columns=list(st.TIMING_COLUMNS), errors="ignore")
                for d in (templates["done", 0], run))
        pd.testing.assert_frame_equal(a, b, check_exact=True)


@pytest.mark.parametrize("state", ["done", "part"])
def test_a_current_record_without_its_checksum_or_with_a_bad_config_is_edited(templates,
                                                                              tmp_path, state):
    """Only a record of a soarbench older than the checksum may lack one; a record edited and
    its checksum dropped (or a config that is not a mapping) is damaged: one line from verify,
    runs and train, no traceback, nothing changed."""
    runs = tmp_path / "runs"
    run = runs / "a"
    shutil.copytree(templates[state, 0], run)
    rec = json.loads((run / "run.json").read_text())
    for edit, why in ((lambda r: r.update(agent="expert"), "edited (its checksum, record_sha256, "
                       "is gone)"), (lambda r: r.update(config="x"), "config is not a mapping"),
                      (lambda r: r.update(code_history=5) or r.pop("checkpoint_s"),
                       "code_history is not a list of attempts")):
        bad = dict(rec)
        edit(bad)
        bad.pop("record_sha256")
        (run / "run.json").write_text(json.dumps(bad))
        assert f"{run / 'run.json'}: {why}" in st.check_run(run, deep=True).problems
        res = cli.invoke(app, ["verify", str(runs)])
        assert res.exit_code == 1 and f"BROKEN {run / 'run.json'}: {why}" in res.output
        res = cli.invoke(app, ["runs", str(runs)])
        assert res.exit_code == 0 and f"{run / 'run.json'}: {why}" in res.output
        before = _snapshot(run)
        with pytest.raises(st.RunDamaged, match="is gone|not a mapping|not a list"):
            rn.run(_cfg(0, tmp_path), run)
        assert _snapshot(run) == before


def _with_schema_version(templates, tmp_path, state: str, version) -> tuple[Path, dict]:
    """A copy of a template run at ``tmp_path/runs/a`` whose record names log schema
    ``version``, its checksum redone (as the soarbench that wrote it would); the run folder and
    the record without its checksum (``version`` not in it), to write other versions from."""
    from soarbench.store.atomic import atomic_write_checked_json

    run = tmp_path / "runs" / "a"
    shutil.copytree(templates[state, 0], run)
    rec = json.loads((run / "run.json").read_text())
    rec.pop("record_sha256")
    atomic_write_checked_json(run / "run.json", {**rec, "schema_version": version})
    return run, rec


@pytest.mark.parametrize("state", ["done", "part"])
def test_a_run_written_by_a_newer_soarbench_is_named_and_neither_read_nor_changed(templates,
                                                                                 tmp_path, state):
    """A record whose log schema is newer than this code's (its checksum intact, as that
    soarbench writes it): its logs may hold columns this code never wrote, so verify names it,
    the report reads nothing and train leaves it as it is, one line each."""
    from soarbench.store.atomic import atomic_write_checked_json
    from soarbench.store.schemas import SCHEMA_VERSION

    runs = tmp_path / "runs"
    newer = str(int(SCHEMA_VERSION) + 1)
    run, rec = _with_schema_version(templates, tmp_path, state, newer)
    why = (f"{run / 'run.json'}: written by a newer soarbench (log schema {newer}; this one reads "
           f"schemas up to {SCHEMA_VERSION}): read it with that version")
    assert st.check_run(run).problems == [why]
    before = _snapshot(run)
    res = cli.invoke(app, ["verify", str(runs)])
    assert res.exit_code == 1 and f"BROKEN {why}" in res.output
    if state == "done":  # the report reads COMPLETED runs only
        res = cli.invoke(app, ["report", str(runs), "--out", str(tmp_path / "report")])
        assert res.exit_code != 0 and why in res.output and not (tmp_path / "report").exists()
    with pytest.raises(st.RunDamaged, match=f"schema {newer}"):  # part: "cannot resume"
        rn.run(_cfg(0, tmp_path), run)
    assert _snapshot(run) == before
    # the schema this code writes, and the record without the field (older soarbench), read
    atomic_write_checked_json(run / "run.json", {**rec, "schema_version": SCHEMA_VERSION})
    assert st.check_run(run).problems == []
    rec.pop("schema_version")
    atomic_write_checked_json(run / "run.json", rec)
    assert st.check_run(run).problems == []


@pytest.mark.parametrize("state", ["done", "part"])
def test_force_does_not_recompute_a_run_of_a_newer_soarbench(templates, tmp_path, state):
    """--force recomputes COMPLETED runs and runs of an older step-log schema, not a run whose
    record names a newer schema: that version reads and resumes it. A COMPLETED one was
    refused, an unfinished one was wiped and recomputed by this older code (the refusal
    without --force even advised it); verify's DEAD line says train refuses it."""
    from soarbench.store.atomic import atomic_write_checked_json
    from soarbench.store.schemas import SCHEMA_VERSION

    runs = tmp_path / "runs"
    newer = str(int(SCHEMA_VERSION) + 1)
    run, rec = _with_schema_version(templates, tmp_path, state, newer)
    before = _snapshot(run)
    for force in (False, True):
        cfg = dataclasses.replace(_cfg(0, tmp_path), force=force)
        with pytest.raises(st.RunDamaged, match="written by a newer soarbench") as exc:
            rn.run(cfg, run)
        assert "--force " not in str(exc.value) and "--force-run" in str(exc.value)
        assert _snapshot(run) == before
    if state == "part":  # a killed worker's record of that version
        atomic_write_checked_json(run / "run.json", {**rec, "schema_version": newer,
                                                     "status": st.RUNNING, "pid": 2**22 + 1})
        res = cli.invoke(app, ["verify", str(runs)])
        (dead,) = [ln for ln in res.output.splitlines() if ln.startswith("DEAD")]
        assert "the next train refuses it" in dead and "--force" not in dead, dead


@pytest.mark.parametrize("version", ["\u00b2", "3\u00b9", "x"])
def test_a_schema_version_that_is_no_ascii_number_is_named_not_a_traceback(templates,
                                                                           tmp_path, version):
    """str.isdigit() holds for '\u00b2' (superscript two), which int() cannot read: the check
    raised ValueError out of check_run (verify's traceback) instead of naming run.json."""
    run, _ = _with_schema_version(templates, tmp_path, "done", version)
    assert st.check_run(run).problems == [
        f"{run / 'run.json'}: schema_version={version!r} is not a schema number"]


def test_old_files_with_a_torn_checkpoint_are_refused_at_resume(templates, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(templates["part", 0], run)
    _strip_checksums(run)  # no size or checksum to compare: only a read finds it
    npz = run / "checkpoint" / "agent.npz"
    npz.write_bytes(npz.read_bytes()[:100])
    before = _snapshot(run)
    with pytest.raises(st.RunDamaged, match="agent.npz: unreadable"):
        rn.run(_cfg(0, tmp_path), run)
    assert _snapshot(run) == before


def test_leftover_temporary_files_are_listed_and_cleaned_alone(templates, tmp_path):
    runs = tmp_path / "runs"
    shutil.copytree(templates["done", 0], runs / "a")
    junk = [runs / "a" / ".run.json.123-456.tmp", runs / "a" / ".episodes.parquet.1-2.tmp"]
    for f in junk:
        f.write_bytes(b"half")
    res = cli.invoke(app, ["verify", str(runs)])
    assert res.exit_code == 1
    assert sorted(ln.split()[1].rstrip(":") for ln in res.output.splitlines()
                  if ln.startswith("LEFTOVER")) == sorted(map(str, junk))
    keep = {p for p in (runs / "a").rglob("*") if p not in junk}
    # a COMPLETED run's steps/ left by a kill before its removal, a killed write inside it:
    # listed once, as the folder
    (runs / "a" / "steps").mkdir()
    (runs / "a" / "steps" / ".episode_0001.parquet.9-9.tmp").write_bytes(b"half")
    res = cli.invoke(app, ["verify", str(runs)])
    assert [ln.split()[1].rstrip(":") for ln in res.output.splitlines()
            if "steps" in ln and ln.startswith("LEFTOVER")] == [str(runs / "a" / "steps")]
    lock = st.RunLock(runs / "a")  # a train took the run after verify's check: left alone
    assert lock.acquire()
    with lock:
        res = cli.invoke(app, ["verify", str(runs), "--clean"])
    assert res.exit_code == 1 and "removed" not in res.output
    assert sum(ln.startswith("LEFTOVER") and "(kept: a train holds its run" in ln
               for ln in res.output.splitlines()) == 3, res.output
    res = cli.invoke(app, ["verify", str(runs), "--clean"])
    assert res.exit_code == 0, res.output  # what it found it removed: no problem is left
    assert sum(ln.startswith("removed") for ln in res.output.splitlines()) == 3
    assert {p for p in (runs / "a").rglob("*")} == keep  # only the temporary files went
    res = cli.invoke(app, ["verify", str(runs)])
    assert res.exit_code == 0 and "1 run(s) checked, 0 problem(s)" in res.output
    for f in junk:  # a train that skips the COMPLETED run removes them too, under its lock
        f.write_bytes(b"half")
    assert rn.run(_cfg(0, tmp_path), runs / "a") == st.COMPLETED
    assert {p for p in (runs / "a").rglob("*")} == keep


def test_a_step_file_gone_before_the_end_fails_the_run_never_completes_it(templates,
                                                                              tmp_path):
    """The end of a run joins its step files: one gone meanwhile (another process, a hand)
    must not give a COMPLETED run with steps missing; the run is recorded FAILED, saying so."""
    run = tmp_path / "run"
    shutil.copytree(templates["part", 0], run)
    real = st.RunStore.compact

    def compact(self):
        self.episode_file(2).unlink()
        real(self)

    mp = pytest.MonkeyPatch()
    mp.setattr(st.RunStore, "compact", compact)
    try:
        with pytest.raises(st.RunDamaged, match=r"the step files of episode\(s\) \[2\] are "
                                                "missing; the run cannot be compacted"):
            rn.run(_cfg(0, tmp_path), run)
    finally:
        mp.undo()
    rec = st.read_json(run / "run.json")
    assert rec["status"] == st.FAILED and "[2] are missing" in rec["error"]
    assert not (run / "steps.parquet").exists()


def test_verify_names_every_damaged_run_and_dead_records(templates, tmp_path):
    runs = tmp_path / "runs"
    shutil.copytree(templates["done", 0], runs / "a")
    shutil.copytree(templates["done", 1], runs / "b")
    shutil.copytree(templates["part", 0], runs / "c")
    (runs / "a" / "steps.parquet").write_bytes(b"PAR1")
    rec = st.read_json(runs / "c" / "run.json")
    rec.update(status=st.RUNNING, pid=2**22 + 1)  # a killed worker's record (no such pid)
    st.atomic_write_checked_json(runs / "c" / "run.json", rec)
    res = cli.invoke(app, ["verify", str(runs)])
    assert res.exit_code == 1
    lines = res.output.splitlines()
    assert [ln for ln in lines if ln.startswith("BROKEN")] == [
        f"BROKEN {runs / 'a' / 'steps.parquet'}: unreadable Parquet (ArrowInvalid)"]
    assert [ln.split()[1] for ln in lines if ln.startswith("DEAD")] == [
        str(runs / "c" / "run.json") + ":"]
    assert "the next train resumes it" in res.output
    # a dead run of another step-log schema cannot resume: verify says what train will do
    rec.update(schema_version="1")
    st.atomic_write_checked_json(runs / "c" / "run.json", rec)
    res = cli.invoke(app, ["verify", str(runs)])
    (dead,) = [ln for ln in res.output.splitlines() if ln.startswith("DEAD")]
    assert "the next train refuses it" in dead and "step-log schema 1" in dead, dead
    rec.update(schema_version=st.SCHEMA_VERSION)
    st.atomic_write_checked_json(runs / "c" / "run.json", rec)
    res = cli.invoke(app, ["runs", str(runs)])
    assert res.exit_code == 0
    (row,) = [ln for ln in res.output.splitlines() if ln.startswith("BROKEN")]
    assert row.endswith(f"{runs / 'a' / 'steps.parquet'}: unreadable Parquet (ArrowInvalid)")
    assert "RUNNING (dead)" in res.output


# ---------------------------------------------------------------------------------------------
# The commands on a damaged database
# ---------------------------------------------------------------------------------------------

TRAIN = ["train", "agent=random", "seed=0..1", "experiment=quick", "hydra/launcher=basic"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """Two COMPLETED runs made by the command line (sweep layout, .hydra/ in each)."""
    runs = tmp_path_factory.mktemp("cli") / "runs"
    res = cli.invoke(app, [*TRAIN, f"runs_dir={runs}"])
    assert res.exit_code == 0, res.output
    return runs


def _copy(trained: Path, tmp_path: Path) -> tuple[Path, dict[int, Path]]:
    runs = tmp_path / "runs"
    shutil.copytree(trained, runs)
    return runs, {int(r["seed"]): Path(r["path"]) for _, r in st.load_runs(runs).iterrows()}


def test_train_stops_at_a_damaged_run_and_force_run_recomputes_it_alone(trained, tmp_path):
    runs, by_seed = _copy(trained, tmp_path)
    rec = st.read_json(by_seed[0] / "run.json")
    original = pd.read_parquet(by_seed[0] / "steps.parquet")
    f = by_seed[0] / "run.json"
    f.write_bytes(f.read_bytes()[:100])  # a COMPLETED run's record, truncated
    before = _snapshot(runs)
    res = cli.invoke(app, [*TRAIN, f"runs_dir={runs}"])
    assert res.exit_code == 2
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert lines == [f"error: {f}: unreadable (not a JSON object); the run is left as it is: "
                     f"recompute this run alone with `soarbench train ... --force-run "
                     f"{rec['run_id']}`"]
    assert _snapshot(runs) == before  # never replanned as new, nothing launched
    res = cli.invoke(app, ["runs", str(runs)])
    assert res.exit_code == 0 and f"BROKEN {rec['run_id']}: {f}: unreadable" in res.output
    res = cli.invoke(app, [*TRAIN, f"runs_dir={runs}", "--force-run", rec["run_id"],
                           "--dry-run"])
    assert res.exit_code == 0 and "recompute (--force-run)" in res.output
    assert "completed (skip)" in res.output and _snapshot(runs) == before
    res = cli.invoke(app, [*TRAIN, f"runs_dir={runs}", "--force-run", rec["run_id"]])
    assert res.exit_code == 0, res.output
    assert st.check_run(by_seed[0]).problems == [] and st.read_json(f)["status"] == st.COMPLETED
    pd.testing.assert_frame_equal(
        pd.read_parquet(by_seed[0] / "steps.parquet").drop(columns=["decision_ms"]),
        original.drop(columns=["decision_ms"]), check_exact=True)
    # the other run's logs and record untouched (Hydra rewrites .hydra/ and the job's log)
    other = str(by_seed[1].relative_to(runs)) + "/"

    def data(snap, prefix=""):
        return {k[len(prefix):]: v for k, v in snap.items() if k.startswith(prefix)
                and not k[len(prefix):].startswith(".hydra") and not k.endswith(".log")}

    assert data(_snapshot(by_seed[1])) == data(before, other)
    res = cli.invoke(app, [*TRAIN, f"runs_dir={runs}", "--force-run", "nope"])
    assert res.exit_code == 2 and "--force-run nope: not a run of this command" in res.output


def test_force_run_waits_out_a_brief_lock_as_a_train_does(trained, tmp_path):
    """verify --clean holds the run's lock for a moment (a brief lock): --force-run waits it
    out, as the runner does, instead of refusing the run as "running elsewhere" (exit 2)."""
    import threading

    runs, by_seed = _copy(trained, tmp_path)
    rec = st.read_json(by_seed[0] / "run.json")
    brief = st.RunLock(by_seed[0], brief=True)  # as store.clean_leftovers holds it
    assert brief.acquire()
    timer = threading.Timer(1.0, brief.release)
    timer.start()
    try:
        res = cli.invoke(app, [*TRAIN, f"runs_dir={runs}", "--force-run", rec["run_id"]])
    finally:
        timer.join()
    assert res.exit_code == 0, res.output
    assert "running elsewhere" not in res.output
    assert st.read_json(by_seed[0] / "run.json")["status"] == st.COMPLETED
    assert st.read_json(by_seed[0] / "run.json")["heartbeat_unix"] > rec["heartbeat_unix"]  # rerun


def test_report_names_every_damaged_run_writes_nothing_and_skip_bad_lists_them(trained,
                                                                                  tmp_path):
    runs, by_seed = _copy(trained, tmp_path)
    steps = by_seed[0] / "steps.parquet"
    table = pd.read_parquet(steps)
    table.iloc[:10].to_parquet(steps, index=False)  # a step log cut short, still readable
    (by_seed[1] / "run.json").write_text("{")
    out = tmp_path / "report"
    res = cli.invoke(app, ["report", str(runs), "--out", str(out)])
    assert res.exit_code == 2
    (line,) = [ln for ln in res.output.splitlines() if ln.strip()]
    assert line.startswith(f"error: 2 corrupt or damaged run(s) under {runs}: ")
    assert f"{steps}: 10 rows, the episode table's steps add up to {len(table)}" in line
    assert f"{by_seed[1] / 'run.json'}: unreadable" in line
    assert not out.exists() and not list(tmp_path.glob(".report*"))
    # with a third, whole run the report is made without the two, naming them in the report
    shutil.copytree(trained, runs / "more")
    for d in list((runs / "more").rglob("run.json")):
        if st.read_json(d)["seed"] != 1:
            shutil.rmtree(d.parent)
    res = cli.invoke(app, ["report", str(runs), "--out", str(out), "--skip-bad"])
    assert res.exit_code == 0, res.output
    index = (out / "index.md").read_text()
    assert f"skipped damaged run {by_seed[1]}" in index
    assert "(damaged, skipped: " in index and "steps.parquet: 10 rows" in index


def test_a_failing_report_leaves_the_old_one_untouched(trained, tmp_path, monkeypatch):
    from soarbench.report import figures

    out = tmp_path / "report"
    out.mkdir()
    (out / "README.md").write_text("notes kept beside the report\n")
    res = cli.invoke(app, ["report", str(trained), "--out", str(out)])
    assert res.exit_code == 0, res.output
    before = _snapshot(out)
    assert "index.md" in before and "README.md" in before
    calls = []

    def fail_late(fig, d, name):  # the report dies while writing its figures
        calls.append(name)
        if len(calls) == 3:
            raise OSError("disk full")
        return real(fig, d, name)

    real = figures.save
    monkeypatch.setattr(figures, "save", fail_late)
    with pytest.raises(OSError, match="disk full"):
        from soarbench.report import build_report

        build_report(trained, out)
    assert _snapshot(out) == before and len(calls) == 3
    assert [p.name for p in tmp_path.iterdir()] == ["report"]  # no half-built folder left


def test_a_run_whose_record_is_deleted_is_named_never_left_out(trained, tmp_path):
    """A run folder holding logs and a checkpoint but no run.json is a damaged run, not no run:
    verify, runs and the report name it; train refuses it (nothing changed); --force-run
    recomputes it."""
    runs, by_seed = _copy(trained, tmp_path)
    rid = st.read_json(by_seed[1] / "run.json")["run_id"]
    (by_seed[1] / "run.json").unlink()
    why = f"{by_seed[1] / 'run.json'}: missing, but the folder holds episodes.parquet"
    res = cli.invoke(app, ["verify", str(runs)])
    assert res.exit_code == 1 and f"BROKEN {why}" in res.output, res.output
    assert "2 run(s) checked, 1 problem(s)" in res.output
    res = cli.invoke(app, ["runs", str(runs)])
    assert f"BROKEN {rid}: {why}" in res.output, res.output
    out = tmp_path / "report"
    res = cli.invoke(app, ["report", str(runs), "--out", str(out)])
    assert res.exit_code == 2 and why in res.output and not out.exists()
    before = _snapshot(runs)
    res = cli.invoke(app, [*TRAIN, f"runs_dir={runs}"])
    assert res.exit_code == 2 and why in res.output and f"--force-run {rid}" in res.output
    assert _snapshot(runs) == before
    res = cli.invoke(app, [*TRAIN, f"runs_dir={runs}", "--force-run", rid])
    assert res.exit_code == 0, res.output
    assert st.read_json(by_seed[1] / "run.json")["status"] == st.COMPLETED


def test_no_job_writes_into_the_folder_of_another_run(tmp_path):
    """Hydra writes a job's .hydra/ into <sweep dir>/<job num> before the runner runs: the same
    jobs in another order go to another sweep folder, a hydra.sweep.dir given again for other
    jobs is refused before launch, and verify finds a .hydra config that is not the run's."""
    runs = tmp_path / "runs"
    quick = ["experiment=quick", "hydra/launcher=basic", f"runs_dir={runs}"]
    for order in ("random,expert", "expert,random"):
        res = cli.invoke(app, ["train", f"agent={order}", *quick, "--force"])
        assert res.exit_code == 0, res.output
    res = cli.invoke(app, ["verify", str(runs)])
    assert res.exit_code == 0 and "2 run(s) checked, 0 problem(s)" in res.output, res.output
    for _, r in st.load_runs(runs).iterrows():  # each folder's Hydra config is its own run's
        assert st.load_config(r["path"]).agent.name == r["agent"]
    sweep = runs / "mine"
    res = cli.invoke(app, ["train", "agent=random", "seed=5", *quick, f"hydra.sweep.dir={sweep}"])
    assert res.exit_code == 0, res.output
    before = _snapshot(runs)
    res = cli.invoke(app, ["train", "agent=expert", "seed=5", *quick, f"hydra.sweep.dir={sweep}"])
    assert res.exit_code == 2
    rid = st.read_json(sweep / "0" / "run.json")["run_id"]
    assert res.output.strip().splitlines() == [
        f"error: hydra.sweep.dir={sweep}: job 0 (expert seed 5) would run in {sweep / '0'}, "
        f"which holds run {rid} (random seed 5); Hydra would overwrite that run's .hydra/: give "
        "another hydra.sweep.dir, or leave it out"]
    assert _snapshot(runs) == before
    expert = next(Path(p) for p in st.load_runs(runs, agent="expert")["path"])
    shutil.copy(expert / ".hydra" / "config.yaml", sweep / "0" / ".hydra" / "config.yaml")
    res = cli.invoke(app, ["verify", str(runs)])
    assert res.exit_code == 1
    (line,) = [ln for ln in res.output.splitlines() if ln.startswith("BROKEN")]
    assert line.startswith(f"BROKEN {sweep / '0' / '.hydra' / 'config.yaml'}: the config of run ")
    assert line.endswith(f"not of this run {rid} (its record's config is the run's)")
    assert st.load_config(sweep / "0").agent.name == "random"  # the record's, not that file's


def test_a_run_to_compute_in_a_folder_it_cannot_write_is_refused_in_the_plan(trained, tmp_path,
                                                                               monkeypatch):
    """A read-only or immutable file of a run that the command would resume or recompute (root
    is refused an immutable one too, which os.access reports): one line before launch, not a
    traceback half-way through the run."""
    runs, by_seed = _copy(trained, tmp_path)
    locked = by_seed[0] / "run.json"
    denied = {locked}
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, **kw: (
        False if Path(p) in denied and mode == os.W_OK else real(p, mode, **kw)))
    before = _snapshot(runs)
    res = cli.invoke(app, [*TRAIN, f"runs_dir={runs}", "--force"])
    assert res.exit_code == 2
    rid = st.read_json(locked)["run_id"]
    assert res.output.strip().splitlines() == [
        f"error: {locked}: not writable (read-only or immutable), and {rid}'s recompute "
        "(--force) writes there: make it writable (chmod u+w, chattr -i), or move the run away"]
    assert _snapshot(runs) == before
    res = cli.invoke(app, [*TRAIN, f"runs_dir={runs}"])  # skipping it writes nothing: no refusal
    assert res.exit_code == 0 and "nothing to do" in res.output
    denied.clear()
    denied.add(by_seed[0] / "train.log")  # Hydra's, in the job's own folder: not the run's
    res = cli.invoke(app, [*TRAIN, f"runs_dir={runs}", "--force", "--dry-run"])
    assert res.exit_code == 0, res.output


def test_compare_names_damaged_and_one_sided_runs_without_a_traceback(trained, tmp_path):
    runs, by_seed = _copy(trained, tmp_path)
    steps = by_seed[0] / "steps.parquet"
    steps.write_bytes(steps.read_bytes()[:200])
    res = cli.invoke(app, ["compare", str(trained), str(runs)])
    assert res.exit_code == 1 and isinstance(res.exception, SystemExit | None), res.exception
    assert f"damaged in {runs}: {steps}: unreadable Parquet" in res.output
    rid = st.read_json(by_seed[0] / "run.json")["run_id"]
    # the same run's COMPLETED copy in the other folder is said to have a damaged twin, not
    # counted as a second, one-sided problem
    assert f"only in {trained}: run {rid} (its copy in {runs} is damaged, above)" in res.output
    assert "1 of 1 shared run(s) equal" in res.output


def test_a_garbled_array_of_a_run_to_resume_is_refused_in_the_plan(templates, tmp_path):
    """A byte flipped inside the checkpoint's arrays of an unfinished run: the quick check reads
    only their directory, so the plan used to say "resume" and the launched job failed (exit 1);
    the plan reads the arrays of a run it is about to resume and refuses it (one line, exit 2)."""
    runs = tmp_path / "runs"
    shutil.copytree(templates["part", 0], runs / "x")
    npz = runs / "x" / "checkpoint" / "agent.npz"
    raw = bytearray(npz.read_bytes())
    raw[int(0.3 * len(raw))] ^= 0xFF
    npz.write_bytes(bytes(raw))
    assert st.check_run(runs / "x").problems == []  # the quick check cannot see it
    before = _snapshot(runs)
    res = cli.invoke(app, ["train", *ARGS, "seed=0", f"runs_dir={runs}", "hydra/launcher=basic"])
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(lines) == 1, res.output
    assert lines[0].startswith("error: ") and str(npz) in lines[0] and "--force-run" in lines[0]
    assert _snapshot(runs) == before


def test_a_completed_run_without_its_checkpoint_says_so_when_its_agent_is_asked_for(templates,
                                                                                   tmp_path):
    """A COMPLETED run's logs are its results (the report reads nothing else), so a run whose
    checkpoint/ was deleted (to save disk) stays whole; load_agent, which needs it, used to say
    the run had no finished episode."""
    run = tmp_path / "run"
    shutil.copytree(templates["done", 0], run)
    assert build.load_agent(run) is not None
    shutil.rmtree(run / st.CHECKPOINT)
    assert not st.check_run(run).broken
    with pytest.raises(FileNotFoundError, match="checkpoint/ is missing, though 3 episode"):
        build.load_agent(run)


# ---------------------------------------------------------------------------------------------
# A run in two folders (two databases merged, a sweep folder copied)


def _first_action_flipped():
    """make_agent whose agent turns its first action of each episode to another: the run of
    the same config (one run id) with other logs, as other code would make it."""
    real = build.make_agent

    def make_agent(cfg, lookahead):
        agent = real(cfg, lookahead)
        begin = agent.begin_episode
        agent.begin_episode = lambda obs, info: (begin(obs, info) + 1) % 9
        return agent

    return make_agent


def _same_tables(report: Path, want: Path) -> None:
    """Every table (CSV) of the report ``want`` is in ``report`` byte for byte."""
    names = sorted(p.name for p in want.glob("*.csv"))
    assert "table1_observations.csv" in names
    for name in names:
        assert (report / name).read_bytes() == (want / name).read_bytes(), name


def _two_databases(templates, tmp_path) -> tuple[Path, Path]:
    """(single, merged): the COMPLETED runs of seeds 0 and 1 in one database, and a copy of it
    to which a test adds other copies of seed 0's run."""
    single, merged = tmp_path / "single", tmp_path / "merged"
    for seed in (0, 1):
        shutil.copytree(templates["done", seed], single / "s" / str(seed))
    shutil.copytree(single, merged)
    return single, merged


def _rows(load, d):
    """A reader's rows of the database ``d`` in a fixed order."""
    return load(d).sort_values(["run_id", "episode"], kind="stable").reset_index(drop=True)


def test_a_run_in_two_folders_is_read_once_and_refused_when_its_copies_differ(
        templates, tmp_path, monkeypatch):
    single, merged = _two_databases(templates, tmp_path)
    # seed 0's run computed again in another folder: the same run id, other timings
    assert rn.run(_cfg(0, tmp_path), merged / "t" / "0") == st.COMPLETED
    run_id = st.read_json(templates["done", 0] / "run.json")["run_id"]
    assert st.read_json(merged / "t" / "0" / "run.json")["run_id"] == run_id
    assert not pd.read_parquet(merged / "t" / "0" / "episodes.parquet")["wall_s"].equals(
        pd.read_parquet(merged / "s" / "0" / "episodes.parquet")["wall_s"])

    # the readers: each run once, the rows of the database without the copy
    for load in (st.load_episodes, st.load_steps):
        pd.testing.assert_frame_equal(_rows(load, merged), _rows(load, single), check_exact=True)
    assert len(st.load_runs(merged)) == 3  # the records: one per folder
    res = cli.invoke(app, ["runs", str(merged)])
    assert res.exit_code == 0 and [ln for ln in res.output.splitlines()
                                   if ln.startswith("COPIES")] == [
        f"COPIES {run_id}: in 2 folders ({merged / 's' / '0'}, {merged / 't' / '0'}); read once "
        "(soarbench verify compares them)"]
    res = cli.invoke(app, ["verify", str(merged)])
    assert res.exit_code == 0, res.output
    assert [ln for ln in res.output.splitlines() if ln.startswith(("COPY", "DIFFER"))] == [
        f"COPY run {run_id}: COMPLETED in {merged / 's' / '0'}, {merged / 't' / '0'} with "
        "equal logs (read once)"]

    # the report and the sweep table: counted once, as from the database without the copy
    for d in (single, merged):
        res = cli.invoke(app, ["report", str(d), "--out", str(tmp_path / f"report_{d.name}")])
        assert res.exit_code == 0, res.output
    assert f"run {run_id} (epsilon_greedy seed 0) is in 2 folders: counted once, from " \
           f"{merged / 's' / '0'}; left out {merged / 't' / '0'} (equal logs)" in (
               tmp_path / "report_merged" / "index.md").read_text()
    _same_tables(tmp_path / "report_merged", tmp_path / "report_single")
    sweep = [cli.invoke(app, ["sweep-table", str(d), "--by", "agent.name", "--episodes", "1..3"])
             for d in (single, merged)]
    assert sweep[0].exit_code == 0 and sweep[1].output == sweep[0].output

    # train plans and runs from the best copy: an INTERRUPTED copy first by path, or in the
    # command's own sweep folder, is left as it is and the run skipped
    (job,), _, _ = expand_jobs([*ARGS, "seed=0", f"runs_dir={merged}"])
    for spare in (merged / "a" / "0", merged / sweep_name([job]) / str(job.num)):
        shutil.copytree(templates["part", 0], spare)
        res = cli.invoke(app, ["train", *ARGS, "seed=0", f"runs_dir={merged}", "--dry-run"])
        assert res.exit_code == 0 and "completed (skip)" in res.output, res.output
        before = _snapshot(spare)
        res = cli.invoke(app, ["train", *ARGS, "seed=0", f"runs_dir={merged}",
                               "hydra/launcher=basic"])
        assert res.exit_code == 0, res.output
        after = _snapshot(spare)
        assert {k: v for k, v in after.items() if not k.startswith(".hydra")
                and not k.endswith(".log")} == {k: v for k, v in before.items()
                                                if not k.startswith(".hydra")
                                                and not k.endswith(".log")}
        assert st.read_json(spare / "run.json")["status"] == st.INTERRUPTED
        # --force-run of a run in several folders: refused, nothing changed
        res = cli.invoke(app, ["train", *ARGS, "seed=0", f"runs_dir={merged}",
                               "--force-run", run_id])
        assert res.exit_code == 2 and "the run is in 3 folders" in res.output, res.output
        assert _snapshot(spare) == after
        shutil.rmtree(spare)

    # a damaged copy first by path: the readers and the report (--skip-bad) take the whole one
    shutil.copytree(templates["done", 0], merged / "a" / "0")
    steps = merged / "a" / "0" / "steps.parquet"
    steps.write_bytes(steps.read_bytes()[:-40])
    pd.testing.assert_frame_equal(_rows(st.load_steps, merged), _rows(st.load_steps, single),
                                  check_exact=True)
    res = cli.invoke(app, ["report", str(merged), "--out", str(tmp_path / "report_damaged"),
                           "--skip-bad"])
    assert res.exit_code == 0, res.output
    _same_tables(tmp_path / "report_damaged", tmp_path / "report_single")
    assert f"left out {merged / 'a' / '0'} (damaged: " in (
        tmp_path / "report_damaged" / "index.md").read_text()
    shutil.rmtree(merged / "a")
    # a copy only the deep check finds damaged (a garbled data page), first by path: the
    # report (--skip-bad) counts the run from the whole copy
    shutil.copytree(templates["done", 0], merged / "a" / "0")
    raw = bytearray(steps.read_bytes())
    raw[len(raw) // 2:len(raw) // 2 + 8] = b"\xff" * 8
    steps.write_bytes(bytes(raw))
    res = cli.invoke(app, ["report", str(merged), "--out", str(tmp_path / "report_garbled"),
                           "--skip-bad"])
    assert res.exit_code == 0, res.output
    _same_tables(tmp_path / "report_garbled", tmp_path / "report_single")
    shutil.rmtree(merged / "a")

    # a copy made by other code (its first actions changed): the same run id, other logs
    shutil.rmtree(merged / "t" / "0")
    monkeypatch.setattr(build, "make_agent", _first_action_flipped())
    assert rn.run(_cfg(0, tmp_path), merged / "t" / "0") == st.COMPLETED
    monkeypatch.undo()
    assert st.read_json(merged / "t" / "0" / "run.json")["run_id"] == run_id
    assert st.check_run(merged / "t" / "0", deep=True).problems == []  # a whole run
    res = cli.invoke(app, ["verify", str(merged)])
    assert res.exit_code == 1
    (line,) = [ln for ln in res.output.splitlines() if ln.startswith(("COPY", "DIFFER"))]
    assert line.startswith(f"DIFFER run {run_id}: ") and "the step logs of two differ" in line
    assert f"soarbench compare {merged / 's' / '0'} {merged / 't' / '0'}" in line
    out = tmp_path / "report_differ"
    res = cli.invoke(app, ["report", str(merged), "--out", str(out)])
    assert res.exit_code == 2 and not out.exists()
    assert (f"run {run_id} (epsilon_greedy seed 0) is COMPLETED in two folders whose step "
            "logs differ") in res.output
    for load in (st.load_episodes, st.load_steps):
        with pytest.raises(st.DuplicateRunError, match=f"run {run_id} .*differ"):
            load(merged)
    res = cli.invoke(app, ["sweep-table", str(merged), "--by", "agent.name"])
    assert res.exit_code == 2 and "COMPLETED in two folders" in res.output
    from soarbench.provenance import agent_times

    assert agent_times(str(merged)).startswith(f"(not read: run {run_id} ")


def test_a_copy_not_finished_must_hold_the_start_of_the_completed_copys_logs(
        templates, tmp_path, monkeypatch):
    single, merged = _two_databases(templates, tmp_path)
    run_id = st.read_json(templates["done", 0] / "run.json")["run_id"]
    spare = merged / "p" / "0"

    # the same code, killed at the start of episode 3: its 2 episodes are the start of the
    # COMPLETED copy's 3, so the run is read once, from the COMPLETED copy
    shutil.copytree(templates["part", 0], spare)
    for load in (st.load_episodes, st.load_steps):
        pd.testing.assert_frame_equal(_rows(load, merged), _rows(load, single), check_exact=True)
    res = cli.invoke(app, ["verify", str(merged)])
    assert res.exit_code == 0, res.output
    assert [ln for ln in res.output.splitlines() if ln.startswith(("COPY", "DIFFER"))] == [
        f"COPY run {run_id}: COMPLETED in {merged / 's' / '0'}; INTERRUPTED in {spare}, the "
        "start of the same logs (read once, from the COMPLETED copy)"]
    res = cli.invoke(app, ["report", str(merged), "--out", str(tmp_path / "report_part")])
    assert res.exit_code == 0, res.output
    assert f"left out {spare} (INTERRUPTED: the start of the same logs)" in (
        tmp_path / "report_part" / "index.md").read_text()
    # its episode table torn: left out and named, the run read from the COMPLETED copy
    table = spare / "episodes.parquet"
    table.write_bytes(table.read_bytes()[:-40])
    pd.testing.assert_frame_equal(_rows(st.load_episodes, merged),
                                  _rows(st.load_episodes, single), check_exact=True)
    res = cli.invoke(app, ["report", str(merged), "--out", str(tmp_path / "report_torn")])
    assert res.exit_code == 0, res.output
    assert f"left out {spare} (INTERRUPTED, unreadable log)" in (
        tmp_path / "report_torn" / "index.md").read_text()
    shutil.rmtree(spare)

    # other code (its first actions changed), killed at the same point: a whole run whose
    # 2 episodes are not the start of the COMPLETED copy's, so which is right is unknown
    monkeypatch.setattr(build, "make_agent", _first_action_flipped())
    monkeypatch.setattr(build, "make_agent", _interrupt_at_episode(3))
    with pytest.raises(KeyboardInterrupt):
        rn.run(_cfg(0, tmp_path), spare)
    monkeypatch.undo()
    assert st.read_json(spare / "run.json")["status"] == st.INTERRUPTED
    assert st.read_json(spare / "run.json")["run_id"] == run_id
    assert st.check_run(spare, deep=True).problems == []
    assert len(pd.read_parquet(spare / "episodes.parquet")) == 2
    res = cli.invoke(app, ["verify", str(merged)])
    assert res.exit_code == 1
    (line,) = [ln for ln in res.output.splitlines() if ln.startswith(("COPY", "DIFFER"))]
    assert line.startswith(f"DIFFER run {run_id}: COMPLETED in {merged / 's' / '0'}; "
                           f"INTERRUPTED in {spare}; the step logs of two differ"), line
    want = (f"run {run_id} (epsilon_greedy seed 0) is COMPLETED in {merged / 's' / '0'} and "
            f"INTERRUPTED in {spare}, whose step logs differ over the episodes both hold: "
            f"soarbench compare {merged / 's' / '0'} {spare} shows where; keep one")
    out = tmp_path / "report_differ"
    res = cli.invoke(app, ["report", str(merged), "--out", str(out)])
    assert res.exit_code == 2 and not out.exists()
    assert want in res.output.replace("\n", " ") or want in res.output, res.output
    with pytest.raises(st.DuplicateRunError) as err:
        st.load_steps(merged)
    assert str(err.value) == want
    with pytest.raises(st.DuplicateRunError, match="whose episode tables differ over"):
        st.load_episodes(merged)

    # no COMPLETED copy: copies not finished are not held to each other (nothing says which
    # is right, and none is counted by the report); the one with the most episodes is read
    shutil.rmtree(merged / "s" / "0")
    shutil.copytree(templates["part", 0], merged / "q" / "0")
    assert len(st.load_episodes(merged, seed=0)) == 2
    res = cli.invoke(app, ["verify", str(merged)])
    assert res.exit_code == 0 and "DIFFER" not in res.output, res.output


def test_verify_leaves_a_live_copy_alone_and_says_what_train_does_with_a_dead_one(
        templates, tmp_path, monkeypatch):
    """A copy of a run beside its COMPLETED copy: a dead RUNNING one is a problem that train
    does not resume (it skips the run); a live one is not checked or compared (its writer is
    between files); a copy whose file goes while verify compares it (a resume truncating it)
    is one CHANGED line, no traceback."""
    _, merged = _two_databases(templates, tmp_path)
    run_id = st.read_json(templates["done", 0] / "run.json")["run_id"]
    spare = merged / "p" / "0"
    shutil.copytree(templates["part", 0], spare)
    rec = st.read_json(spare / "run.json")
    rec.update(status=st.RUNNING, pid=2**22 + 1, heartbeat_unix=time.time())  # no such pid
    st.atomic_write_checked_json(spare / "run.json", rec)
    res = cli.invoke(app, ["verify", str(merged)])
    assert res.exit_code == 1
    (dead,) = [ln for ln in res.output.splitlines() if ln.startswith("DEAD")]
    assert dead.endswith(f"the run is COMPLETED in {merged / 's' / '0'}, so train skips it: "
                         "remove this copy)"), dead
    # the same copy while a train writes it (a fresh heartbeat of a live process on this host)
    rec.update(pid=os.getppid(), heartbeat_unix=time.time())
    st.atomic_write_checked_json(spare / "run.json", rec)
    res = cli.invoke(app, ["verify", str(merged)])
    assert res.exit_code == 0, res.output
    assert f"LIVE {spare}: its job is writing it; not checked" in res.output
    assert not [ln for ln in res.output.splitlines() if ln.startswith(("COPY", "DIFFER"))]
    # dead again, and a step file listed but gone by the time it is read
    rec.update(status=st.INTERRUPTED, pid=2**22 + 1)
    st.atomic_write_checked_json(spare / "run.json", rec)
    real = st.RunStore.step_files

    def step_files(self):
        files = real(self)
        return files + [self.episode_file(len(files) + 1)] if self.path == spare else files

    monkeypatch.setattr(st.RunStore, "step_files", step_files)
    res = cli.invoke(app, ["verify", str(merged)])
    assert res.exit_code == 1 and isinstance(res.exception, SystemExit | None), res.exception
    (line,) = [ln for ln in res.output.splitlines() if ln.startswith(("COPY", "DIFFER",
                                                                      "CHANGED"))]
    assert line.startswith(f"CHANGED run {run_id}: a copy changed while verify compared its "
                           "copies (FileNotFoundError"), line


def test_a_resume_under_other_code_keeps_the_code_of_every_attempt(templates, tmp_path,
                                                                   monkeypatch, caplog):
    """git_commit and versions describe the last attempt; code_history keeps the code of each
    attempt that added episodes, so a run whose episodes came from two versions says so (and
    the provenance note names both commits)."""
    from soarbench import provenance
    from soarbench.store import rundir

    runs = tmp_path / "runs"
    run = runs / "s" / "0"
    shutil.copytree(templates["part", 0], run)
    first = st.read_json(run / "run.json")
    monkeypatch.setattr(rundir, "git_commit", lambda: ("f" * 40, True))
    with caplog.at_level("WARNING", logger="soarbench.runner"):
        assert rn.run(_cfg(0, tmp_path), run) == st.COMPLETED
    rec = st.read_json(run / "run.json")
    assert rec["git_commit"] == "f" * 40 and rec["git_dirty"] is True
    assert [(h["from_episode"], h["git_commit"], h["git_dirty"]) for h in rec["code_history"]] \
        == [(1, first["git_commit"], first["git_dirty"]), (3, "f" * 40, True)]
    assert any("resumed under other code than episodes 1..2" in r.getMessage()
               for r in caplog.records), caplog.text
    named = provenance.run_commits(str(runs))
    assert f"`{'f' * 40}+dirty`" in named and str(first["git_commit"]) in named
    # a resume under the same code adds no entry
    monkeypatch.undo()
    run2 = runs / "s" / "1"
    shutil.copytree(templates["part", 0], run2)
    assert rn.run(_cfg(0, tmp_path), run2) == st.COMPLETED
    assert len(st.read_json(run2 / "run.json")["code_history"]) == 1


@pytest.mark.parametrize("state, name", [("done", "steps.parquet"),
                                         ("part", "steps/episode_0001.parquet")])
def test_a_log_whose_run_id_column_is_renamed_is_named_by_verify_without_a_traceback(
        templates, tmp_path, state, name):
    """A byte flipped in a step file's footer can rename a column and still read whole: the
    deep check names the file (no KeyError out of ``soarbench verify``), nothing changes."""
    runs = tmp_path / "runs"
    run = runs / "a"
    shutil.copytree(templates[state, 0], run)
    f = run / name
    t = pq.read_table(f)
    pq.write_table(t.rename_columns(["run_iD", *t.column_names[1:]]), f)
    before = _snapshot(run)
    assert any(str(f) in p and "run_id" in p for p in st.check_run(run, deep=True).problems)
    res = cli.invoke(app, ["verify", str(runs)])
    assert res.exit_code == 1 and f"BROKEN {f}: " in res.output, res.output
    assert _snapshot(run) == before


@pytest.mark.parametrize("state", ["done", "part"])
def test_a_record_whose_config_hash_is_not_its_configs_is_named_by_verify(templates, tmp_path,
                                                                           state):
    """run.json rewritten with its checksum redone but a config_hash (or run_id) that is not
    its config's: the deep check names run.json even when .hydra/ is gone (copied without
    hidden folders), one line from verify, nothing changed."""
    runs = tmp_path / "runs"
    run = runs / "a"
    shutil.copytree(templates[state, 0], run)
    shutil.rmtree(run / ".hydra", ignore_errors=True)
    rec = {k: v for k, v in st.read_json(run / "run.json").items() if k != "record_sha256"}
    for field, value, why in (("config_hash", "0" * 64, "is not the hash of its config"),
                              ("run_id", "0" * 12, "is not its config_hash's")):
        st.atomic_write_checked_json(run / "run.json", {**rec, field: value})
        before = _snapshot(run)
        problems = st.check_run(run, deep=True).problems
        assert any(p.startswith(f"{run / 'run.json'}: ") and why in p for p in problems), problems
        res = cli.invoke(app, ["verify", str(runs)])
        assert res.exit_code == 1 and why in res.output, res.output
        assert _snapshot(run) == before


def test_a_step_log_torn_on_disk_stops_the_report_though_its_footer_reads(trained, tmp_path):
    """A block of a COMPLETED run's steps.parquet zeroed (a crash, a bad copy): the footer and
    the run_id column still read, so train skips the run, but verify and the report (which
    reads every COMPLETED run's log) name it: exit 2, nothing written."""
    runs, by_seed = _copy(trained, tmp_path)
    steps = by_seed[1] / "steps.parquet"
    data = steps.read_bytes()
    mid = len(data) // 2
    steps.write_bytes(data[:mid] + bytes(64) + data[mid + 64:])
    assert not st.check_run(by_seed[1]).broken  # the quick check reads the footer only
    out = tmp_path / "report"
    res = cli.invoke(app, ["report", str(runs), "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert f"{steps}: garbled or replaced" in res.output
    assert not out.exists() and not list(tmp_path.glob(".report*"))


@pytest.mark.parametrize("stray", ["episode_0001 (copy).parquet", "episode_01.parquet"])
def test_a_stray_file_among_the_step_files_is_named_and_the_resume_refused(templates, tmp_path,
                                                                          stray):
    """A file beside an unfinished run's step files (a file manager's copy of one) is named
    by verify and refuses the resume in one line (no ValueError half-way), nothing changed."""
    runs = tmp_path / "runs"
    run = runs / "a"
    shutil.copytree(templates["part", 0], run)
    shutil.copy(run / "steps" / "episode_0001.parquet", run / "steps" / stray)
    why = f"{run / 'steps' / stray}: not a step file this run wrote"
    assert any(p.startswith(why) for p in st.check_run(run, deep=True).problems)
    res = cli.invoke(app, ["verify", str(runs)])
    assert res.exit_code == 1 and f"BROKEN {why}" in res.output, res.output
    before = _snapshot(run)
    with pytest.raises(st.RunDamaged, match="not a step file"):
        rn.run(_cfg(0, tmp_path), run)
    assert _snapshot(run) == before
