"""The provenance note names the code the runs imported, not whatever HEAD is when it is written."""

from soarbench import provenance
from soarbench import runner as rn
from soarbench import store as st
from tests._compose import compose


def test_note_names_the_commit_of_the_run_records_and_each_agents_times(tmp_path):
    runs = tmp_path / "runs"
    cfg = compose("agent=random", "seed=0", f"runs_dir={runs}", "experiment.episodes=2",
                  "experiment.max_steps=10")
    assert rn.run(cfg, runs / "r0") == st.COMPLETED
    rec = st.read_json(runs / "r0" / "run.json")
    rec["git_commit"] = "f" * 40  # as if run by another commit than this checkout's HEAD
    rec["git_dirty"] = False  # (this checkout may have uncommitted changes)
    (first,) = rec["code_history"]  # one attempt: the same code
    first.update(git_commit="f" * 40, git_dirty=False)
    st.atomic_write_json(runs / "r0" / "run.json", rec)
    out = tmp_path / "RUN.md"
    provenance.main(["--out", str(out), "--wall-s", "90", "--command", "make x",
                     "--runs", str(runs)])
    text = out.read_text()
    assert f"code of the runs (their records): `{'f' * 40}`" in text
    assert "training wall time: 1.5 min" in text
    (row,) = [ln for ln in text.splitlines() if ln.startswith("| random |")]
    assert row.split("|")[2:4] == [" 1 ", " 1 "]  # one run, completed
    # a run from a work tree that differed from its commit says so
    rec["git_dirty"] = True
    first["git_dirty"] = True
    st.atomic_write_json(runs / "r0" / "run.json", rec)
    provenance.main(["--out", str(out), "--wall-s", "90", "--command", "make x",
                     "--runs", str(runs)])
    assert f"code of the runs (their records): `{'f' * 40}+dirty`" in out.read_text()
