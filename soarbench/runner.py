"""One run: config -> environment + agent -> episodes -> run database.

## Description

The loop reads top to bottom (CleanRL style): build the environment from the config, build the
agent on the environment's no-wind look-ahead model, then for each episode k reset the environment
to the start state of episode k of trial ``seed``, let the agent choose, step, let the agent learn
(one step of the paper's Algorithm 1 per transition) and log the transition.

## Step row

The state columns are ``info`` after the transition. ``q_value``, ``info_value``, ``omega`` and
``decision_ms`` come from ``agent.last_decision`` read *before* ``observe()``: the decision that
chose the action just taken. ``n_obs`` is read after ``observe()``, when the transition's point has
been offered to the GP.

## Resume

After every episode its step log, the episode row and an agent checkpoint are written (atomically,
in that order). A rerun of a run that did not complete loads the checkpoint, drops the logs of any
later, unfinished episode and continues from the next one; environment starts depend only on
(seed, episode), so the resumed run is bit for bit the uninterrupted one.

## Entry points

``run(cfg, run_dir)`` does one run in a given folder; ``job(cfg)`` is the Hydra task: it finds the
run's folder (by config hash under ``runs_dir``, else Hydra's job folder) and calls ``run``.
``hydra_main`` is the ``@hydra.main`` application that ``soarbench train`` drives.
"""

from __future__ import annotations

import logging
import shutil
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import hydra
import numpy as np
from omegaconf import DictConfig

from soarbench import build
from soarbench import store as st
from soarbench.config import CONF_DIR, SB3_KINDS, RunConfig, register_configs
from soarbench.signals import Interrupted, raise_if_interrupted, sigterm_as_exception
from soarbench.steplog import DECISION_DEFAULTS, STATE_COLUMNS, StepLog  # noqa: F401 (re-exported)

log = logging.getLogger("soarbench.runner")

EXIT_SIGTERM = 143  # 128 + SIGTERM, the shell's code for a process stopped by SIGTERM
# a run's lock held briefly (verify --clean, a launch recording its dead jobs) is waited for
BRIEF_LOCK_WAIT_S = 30.0


# ---------------------------------------------------------------------------------------------
# Progress
# ---------------------------------------------------------------------------------------------

class LogProgress:
    """Plain log lines, one per episode (not a terminal, or jobs in worker processes)."""

    def __init__(self, label: str, episodes: int):
        self.label, self.episodes = label, episodes
        self.terminations: dict[str, int] = {}

    def __enter__(self) -> LogProgress:
        return self

    def __exit__(self, *exc: Any) -> None:
        pass

    def step(self, steps_in_episode: int) -> None:
        pass

    def episode(self, k: int, row: dict[str, Any]) -> None:
        t = row["termination"]
        self.terminations[t] = self.terminations.get(t, 0) + 1
        log.info("%s episode %d/%d: %d steps, %s, reward %.1f, n_obs %d, %.1f s", self.label, k,
                 self.episodes, row["steps"], t, row["total_reward"], row["n_obs"], row["wall_s"])


class RichProgress(LogProgress):
    """A rich progress bar: episodes done, steps of the current episode, terminations so far."""

    def __init__(self, label: str, episodes: int, done: int):
        super().__init__(label, episodes)
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

        self.bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                            TextColumn("steps {task.fields[steps]}  {task.fields[ends]}"))
        self.task = self.bar.add_task(label, total=episodes, completed=done, steps=0, ends="")

    def __enter__(self) -> RichProgress:
        from rich.logging import RichHandler

        # Terminal log lines go through the bar's console, above the bar, not across it; the
        # job's log file keeps its own handler.
        root = logging.getLogger()
        self._moved = [h for h in root.handlers
                       if type(h) is logging.StreamHandler]  # not FileHandler (a subclass)
        for h in self._moved:
            root.removeHandler(h)
        self._rich = RichHandler(console=self.bar.console, show_path=False)
        root.addHandler(self._rich)
        self.bar.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.bar.stop()
        root = logging.getLogger()
        root.removeHandler(self._rich)
        for h in self._moved:
            root.addHandler(h)

    def step(self, steps_in_episode: int) -> None:
        self.bar.update(self.task, steps=steps_in_episode)

    def episode(self, k: int, row: dict[str, Any]) -> None:
        super().episode(k, row)
        ends = " ".join(f"{t}={n}" for t, n in sorted(self.terminations.items()))
        self.bar.update(self.task, completed=k, ends=ends)


def make_progress(label: str, episodes: int, done: int, interactive: bool) -> LogProgress:
    if interactive and sys.stdout.isatty():
        return RichProgress(label, episodes, done)
    return LogProgress(label, episodes)


# ---------------------------------------------------------------------------------------------
# The loop
# ---------------------------------------------------------------------------------------------

def run_episodes(cfg: RunConfig, run_id: str, env, agent, store: st.RunStore, first: int,
                 progress: LogProgress) -> None:
    """Episodes ``first`` .. cfg.experiment.episodes, each logged and checkpointed when done."""
    commands = np.asarray(env.unwrapped.lookahead_model().action_commands)
    wall_s = float(store.record.get("wall_s") or 0.0)
    for k in range(first, cfg.experiment.episodes + 1):
        t0 = time.perf_counter()
        obs, info = env.reset(seed=cfg.seed, options={"episode": k})
        start = np.asarray(info["state"], dtype=np.float64)
        steps = StepLog(run_id, k, cfg.experiment.max_steps, commands)
        action = agent.begin_episode(obs, info)
        while True:
            decision = dict(agent.last_decision)  # the decision that chose `action`
            obs, reward, terminated, truncated, info = env.step(action)
            next_action = agent.observe(reward, obs, info, terminated, truncated)
            steps.add(action, reward, info, decision, agent.n_obs)
            progress.step(steps.n)
            raise_if_interrupted()  # a SIGTERM or Ctrl-C its handler raised inside a finaliser
            if terminated or truncated:
                break
            action = next_action

        table = steps.table()
        rewards = table.column("reward").to_numpy()
        gains = table.column("energy_gain_jpkg").to_numpy()
        row = {
            "run_id": run_id, "episode": k, "steps": steps.n,
            "total_reward": float(rewards.sum()), "mean_reward_per_step": float(rewards.mean()),
            "mean_energy_gain_per_step": float(gains.mean()),
            "termination": steps.termination[steps.n - 1], "n_obs": int(agent.n_obs),
            "bv_size": int(agent.bv_size), "start_x_m": float(start[0]),
            "start_y_m": float(start[1]), "start_alt_m": float(start[2]),
            "wall_s": time.perf_counter() - t0,
        }
        # Order matters for resume: logs first, checkpoint last (it marks the episode done).
        store.write_episode_steps(k, table)
        store.append_episode(row)
        # The checkpoint's files are written now; their commit (fsync, the swap, then the
        # record) runs behind the next episode, which joins it before it writes its own logs.
        wall_s += float(row["wall_s"])  # type: ignore[arg-type]  # the float set above
        arrays, meta = agent.state_dict()
        store.save_checkpoint(arrays, meta, {"episodes_done": k, "run_id": run_id,
                                             "next_episode": k + 1, "seed": cfg.seed},
                              record={"episodes_done": k, "wall_s": wall_s}, background=True)
        progress.episode(k, row)


def run(cfg: Any, run_dir: str | Path, overrides: list[str] | tuple[str, ...] = (),
        interactive: bool = False) -> str:
    """Do (or resume, or skip) one run in ``run_dir``; return its final status.

    The run's lock is taken before anything is written (a live holder: RUNNING is returned and
    the run left alone), the folder is read through the store's checked loader, and the store's
    ``plan`` decides: skip a COMPLETED run (unless ``cfg.force``), refuse a damaged one
    (:class:`store.RunDamaged`, nothing changed), else resume from the last finished episode (a
    deep-RL run from its checkpoint's step) or start afresh. A failure is recorded as FAILED
    with its traceback and re-raised; SIGTERM and Ctrl-C are recorded as INTERRUPTED and
    re-raised.
    """
    c = build.check(cfg)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    h = st.config_hash(c)
    label = f"{st.run_id_of(h)} {c.agent.name} seed={c.seed}"
    lock = st.RunLock(run_dir)
    if not lock.acquire(wait_brief_s=BRIEF_LOCK_WAIT_S):
        holder = lock.holder() or {}
        log.warning("%s: running elsewhere (pid %s on %s holds %s); left alone", label,
                    holder.get("pid"), holder.get("host"), lock.file)
        return st.RUNNING
    try:
        return _run_locked(c, run_dir, lock, list(overrides), interactive, label)
    except st.LockLost as exc:  # paused past its heartbeat and taken over: the run is theirs
        log.warning("%s: %s", label, exc)
        return st.RUNNING
    finally:
        lock.release()


def _run_locked(c: RunConfig, run_dir: Path, lock: st.RunLock, overrides: list[str],
                interactive: bool, label: str) -> str:
    from threadpoolctl import threadpool_limits

    h, g = st.config_hash(c), st.group_hash(c)
    run_id = st.run_id_of(h)
    state = st.check_run(run_dir)
    if state.config_hash is None:
        state.config_hash = h  # an unidentified record in this job's own folder: this run's
    if state.config_hash != h:
        raise st.RunDamaged(f"{run_dir} holds run {state.run_id}, not {run_id}: give it its own "
                            "folder")
    todo = st.plan_run(state, c.force)
    if todo.action is st.Action.ELSEWHERE:  # a live record without a lock (an older soarbench)
        rec = state.record or {}
        log.warning("%s: RUNNING in pid %s on %s (heartbeat %s); left alone", label,
                    rec.get("pid"), rec.get("host"), rec.get("heartbeat_at"))
        return st.RUNNING
    if todo.action is st.Action.REFUSE:
        raise st.RunDamaged(todo.reason)
    st.remove_leftovers(state)  # temporary files of killed writers (we hold the lock)
    if todo.action is st.Action.SKIP:
        log.info("%s: COMPLETED already in %s (use --force to recompute)", label, run_dir)
        return st.COMPLETED

    store = st.RunStore(run_dir, guard=lock.ensure_held)  # no write once the lock is lost
    ckpt = store.load_checkpoint() if todo.action is st.Action.RESUME else None
    done = int(ckpt[2]["episodes_done"]) if ckpt else 0
    try:
        # built and restored before any log is touched: a checkpoint this code cannot restore
        # leaves the run as it was
        if c.agent.kind in SB3_KINDS:  # SB3's own loop builds and restores them (sb3_runner)
            env = agent = None
        else:
            env, agent = build.make_env_and_agent(c)
            if ckpt is not None:
                build.restore_agent(agent, ckpt[0], ckpt[1], run_dir)
    except (st.CheckpointError, st.LockLost):
        raise
    except Exception:
        # (a lost lock raises LockLost here: nothing written)
        store.start(c, h, g, overrides, done, resumed=ckpt is not None)
        _finish_if_ours(store, st.FAILED)
        raise
    if todo.action is st.Action.RECOMPUTE:
        store.wipe()
    (run_dir / st.STEPS_FILE).unlink(missing_ok=True)  # rebuilt from steps/ at the end
    store.truncate(done)
    rec = store.start(c, h, g, overrides, done, resumed=ckpt is not None)
    history = rec.get("code_history") or []
    if ckpt is not None and len(history) > 1 and history[-1]["from_episode"] == done + 1:
        before, now = history[-2], history[-1]
        made = (f"the steps before step {ckpt[2].get('steps_done')}" if c.agent.kind in SB3_KINDS
                else f"episodes {before['from_episode']}..{done}")
        log.warning("%s: resumed under other code than %s (commit %s%s, now %s%s, or other "
                    "package versions): its record keeps both (code_history); soarbench compare "
                    "against a fresh run tells whether they agree", label, made,
                    str(before["git_commit"])[:10], "+dirty" if before["git_dirty"] else "",
                    str(now["git_commit"])[:10], "+dirty" if now["git_dirty"] else "")
    if done and c.agent.kind not in SB3_KINDS:  # a deep-RL run counts steps (sb3_runner says)
        log.info("%s: resuming after episode %d of %d", label, done, c.experiment.episodes)

    def beat() -> None:
        try:
            store.heartbeat()
        except st.LockLost:
            return  # the main thread stops at its next write
        lock.refresh()

    try:
        with st.Heartbeat(beat), threadpool_limits(limits=c.blas_threads), \
                sigterm_as_exception():
            if c.agent.kind in SB3_KINDS:  # deep-RL baselines: a step budget, SB3's loop
                from soarbench import sb3_runner

                sb3_runner.train(c, run_id, store, ckpt, label)
            else:
                with make_progress(label, c.experiment.episodes, done, interactive) as progress:
                    run_episodes(c, run_id, env, agent, store, done + 1, progress)
            store.compact()
        store.finish(st.COMPLETED)
    except st.LockLost:
        raise  # the new holder's record and logs are not this process's to mark
    except (KeyboardInterrupt, Interrupted):
        _finish_if_ours(store, st.INTERRUPTED)
        raise
    except BaseException:
        _finish_if_ours(store, st.FAILED)
        raise
    # COMPLETED is on disk: a Ctrl-C or SIGTERM from here on (deleting a spare checkpoint of
    # hundreds of MB takes a while) leaves leftovers that verify removes, never another status
    shutil.rmtree(run_dir / st.STEPS_DIR, ignore_errors=True)
    store.drop_spare()
    return st.COMPLETED


def _finish_if_ours(store: st.RunStore, status: str) -> None:
    """Record how the run ended, unless its lock was taken over meanwhile: then the record is the
    new holder's, and the exception being handled (Ctrl-C, SIGTERM, a failure) goes on as it is,
    with its own exit code."""
    try:
        store.finish(status, error=traceback.format_exc())
    except st.LockLost:
        pass


def _discard_fresh_dir(out_dir: Path) -> None:
    """Remove the folder Hydra just made for a job whose run already lives elsewhere."""
    if not (out_dir / st.RECORD).exists() and all(
            p.name == ".hydra" or p.suffix == ".log" for p in out_dir.iterdir()):
        shutil.rmtree(out_dir, ignore_errors=True)


def job(cfg: DictConfig) -> str:
    """The Hydra task: one run in Hydra's job folder, or where its config hash already lives."""
    from hydra.core.hydra_config import HydraConfig

    hc = HydraConfig.get()
    c = build.check(cfg)
    out_dir = Path(hc.runtime.output_dir)
    run_dir = out_dir
    h = st.config_hash(c)
    own = st.read_json(out_dir / st.RECORD) or {}
    # found by its hash anywhere under runs_dir, a damaged record too (by its .hydra config);
    # a run in several folders: the one the command's plan named (locate_runs' best copy)
    existing = st.locate_runs(c.runs_dir, only=h).get(h)
    if existing is None and own.get("config_hash") == h:
        existing = out_dir  # a sweep folder outside runs_dir (hydra.sweep.dir)
    if existing is not None and existing.resolve() != out_dir.resolve():
        run_dir = existing
        _discard_fresh_dir(out_dir)
    interactive = hc.runtime.choices.get("hydra/launcher") == "basic"
    try:
        return run(c, run_dir, overrides=list(hc.overrides.task), interactive=interactive)
    except st.CheckpointError as exc:
        log.error("%s", exc)  # one line; the run is left as it is
        return st.BROKEN


def _task(cfg: DictConfig) -> str:
    return job(cfg)


register_configs()
hydra_main = hydra.main(config_path=CONF_DIR, config_name="config", version_base="1.3")(_task)
