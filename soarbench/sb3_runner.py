"""Deep-RL baselines as soarbench runs: stable-baselines3 PPO and DQN on the same env and starts.

## Description

``agent=ppo`` and ``agent=dqn`` go through the same ``soarbench train`` as every agent; the
runner hands a run of kind ``ppo`` or ``dqn`` to :func:`train`, which drives SB3's own ``learn``
loop instead of the episode loop (SB3 owns the loop; an agent that chooses one action at a time
cannot be wrapped around it). Everything is SB3's: MlpPolicy, its default hyperparameters
(``agent.sb3.hyperparams`` adds keyword arguments; empty means untuned), one env (a
``DummyVecEnv``), and with ``agent.sb3.normalize`` its ``VecNormalize`` on observations and
rewards at its defaults. The budget is ``agent.sb3.total_steps`` env steps.

## What a run writes

The same run record, step log and episode table as every other agent (docs/design.md section 4):
training episode k is episode k of trial ``seed`` of the env (the same start states the GP
agents see), its step rows carry NaN for the GP's decision columns and ``n_obs`` counts the
training steps so far; ``bv_size`` is the DQN replay buffer's fill as the loop last read it
(in the callback of the step before the episode's last, before SB3 stores that step: ``n_obs - 2``
until the buffer is full; PPO keeps no points: 0). The episode under way when the budget runs
out is not logged. Besides, the evaluation table
(``evals.parquet``, ``store.EVAL_SCHEMA``): the deterministic policy on held-out starts at step
0, every ``agent.sb3.eval_every`` steps and after the last step (``final_eval_starts`` of them).

## Checkpoints and resume

Every ``agent.sb3.checkpoint_every`` steps, at the start of a rollout (PPO collects
``n_steps`` = 2048 steps between updates, so its checkpoints fall on a rollout boundary; DQN's
every ``train_freq`` = 4 steps), the logs so far are written and then one checkpoint through the
store: the SB3 model (``model.save``: policy, optimiser, counters, last observation), the
VecNormalize statistics, DQN's replay buffer (its filled part, as arrays), the generator states
(torch, numpy's global, Python's, the action space's), the env mid-episode and the rows of the
episode under way. A resumed run goes back to its last checkpoint and recomputes the rest, so its
logs equal an uninterrupted run's as far as SB3 allows (same torch build, one thread). Unlike the
GP agents, which checkpoint after every episode, up to ``checkpoint_every`` steps are recomputed.
"""

from __future__ import annotations

import io
import json
import logging
import random
import time
from typing import Any

import gymnasium as gym
import numpy as np
import pyarrow as pa

from soarbench import build
from soarbench import store as st
from soarbench.config import RunConfig
from soarbench.env import SoaringEnv
from soarbench.signals import raise_if_interrupted
from soarbench.steplog import DECISION_DEFAULTS, StepLog, episode_row

log = logging.getLogger("soarbench.sb3")

missing_reason = build.sb3_missing_reason  # None when torch and stable-baselines3 import


# ---------------------------------------------------------------------------------------------
# The training env: episode k of trial `seed`, every transition logged
# ---------------------------------------------------------------------------------------------

class LoggedEnv(gym.Wrapper):
    """The SoaringEnv of one trial as SB3 trains on it.

    Every reset starts the next episode of trial ``seed`` (whatever seed SB3 passes: the starts
    are the env's, as for every agent). Each transition goes into a :class:`StepLog`; a finished
    episode is kept as (step table, episode row) in ``finished`` until the loop writes it.
    """

    def __init__(self, env: gym.Env, run_id: str, seed: int, max_steps: int):
        super().__init__(env)
        soaring = env.unwrapped
        assert isinstance(soaring, SoaringEnv)
        self.soaring = soaring
        self.run_id, self.seed, self.max_steps = run_id, int(seed), int(max_steps)
        self.commands = np.asarray(soaring.lookahead_model().action_commands)
        self.next_episode = 1
        self.episodes_done = 0  # training episodes finished
        self.steps_total = 0  # training transitions so far
        self.bv_size: int | None = 0  # set by the loop: the replay buffer's fill (DQN)
        self.finished: list[tuple[pa.Table, dict[str, Any]]] = []
        self.steplog: StepLog | None = None
        self.start_state = np.zeros(7)
        self._t0 = time.perf_counter()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        k = self.next_episode
        obs, info = self.env.reset(seed=self.seed, options={"episode": k})
        self.next_episode = k + 1
        self.steplog = StepLog(self.run_id, k, self.max_steps, self.commands)
        self.start_state = np.asarray(info["state"], dtype=np.float64).copy()
        self._t0 = time.perf_counter()
        return obs, info

    def step(self, action):
        a = int(action)
        obs, reward, terminated, truncated, info = self.env.step(a)
        self.steps_total += 1
        assert self.steplog is not None
        self.steplog.add(a, reward, info, DECISION_DEFAULTS, self.steps_total)
        if terminated or truncated:
            table = self.steplog.table()
            row = episode_row(self.run_id, self.steplog.episode, table, self.start_state,
                              self.steps_total, self.bv_size, time.perf_counter() - self._t0)
            self.finished.append((table, row))
            self.episodes_done += 1
        return obs, reward, terminated, truncated, info

    def state_dict(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        arrays: dict[str, np.ndarray] = {"start_state": self.start_state.copy()}
        meta: dict[str, Any] = {"next_episode": self.next_episode,
                                "episodes_done": self.episodes_done,
                                "steps_total": self.steps_total,
                                "bv_size": self.bv_size,
                                "env": self.soaring.episode_state(), "steplog": None}
        if self.steplog is not None:
            a, m = self.steplog.state_dict()
            arrays.update(a)
            meta["steplog"] = m
        return arrays, meta

    def load_state_dict(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        self.next_episode = int(meta["next_episode"])
        self.episodes_done = int(meta["episodes_done"])
        self.steps_total = int(meta["steps_total"])
        # the loop's last reading of the replay fill (an episode ending on the first step after
        # a resume logs it); None in a checkpoint from before it was kept: train sets it then
        self.bv_size = meta.get("bv_size")
        self.soaring.set_episode_state(meta["env"])
        self.start_state = np.asarray(arrays["start_state"], dtype=np.float64).copy()
        if meta["steplog"] is not None:
            self.steplog = StepLog(self.run_id, int(meta["steplog"]["episode"]), self.max_steps,
                                   self.commands)
            self.steplog.load_state_dict(arrays, meta["steplog"])


# ---------------------------------------------------------------------------------------------
# Evaluation on held-out starts
# ---------------------------------------------------------------------------------------------

def evaluate(model, normalizer, envs: list, eval_trial_seed: int) -> list[dict[str, Any]]:
    """The deterministic policy flown from episodes 1..len(envs) of trial ``eval_trial_seed``,
    one env each.

    All episodes step in lockstep (one policy call per step for all of them); no generator is
    drawn from, so an evaluation leaves the training run exactly as it was.
    """
    n_starts = len(envs)
    obs = np.zeros((n_starts, 3))
    starts, e_start = np.zeros((n_starts, 3)), np.zeros(n_starts)
    for i, env in enumerate(envs):
        obs[i], info = env.reset(seed=eval_trial_seed, options={"episode": i + 1})
        starts[i], e_start[i] = info["state"][:3], info["energy_jpkg"]
    rows: list[dict[str, Any] | None] = [None] * n_starts
    reward_sum, gain_sum, n = np.zeros(n_starts), np.zeros(n_starts), np.zeros(n_starts, int)
    live: list[int] = list(range(n_starts))
    while live:
        o = obs[live]
        if normalizer is not None:
            o = normalizer.normalize_obs(o)
        actions, _ = model.predict(o, deterministic=True)
        still = []
        for i, a in zip(live, np.asarray(actions).reshape(-1), strict=True):
            obs[i], r, term, trunc, info = envs[i].step(int(a))
            reward_sum[i] += r
            gain_sum[i] += info["energy_gain_jpkg"]
            n[i] += 1
            if term or trunc:
                rows[i] = {"eval_episode": i + 1, "start_x_m": starts[i, 0],
                           "start_y_m": starts[i, 1], "start_alt_m": starts[i, 2],
                           "eval_steps": int(n[i]), "total_reward": float(reward_sum[i]),
                           "mean_energy_gain_per_step": float(gain_sum[i] / n[i]),
                           "energy_gain_jpkg": float(info["energy_jpkg"] - e_start[i]),
                           "termination": info["termination"]}
            else:
                still.append(i)
        live = still
    return [r for r in rows if r is not None]


# ---------------------------------------------------------------------------------------------
# Checkpoint contents
# ---------------------------------------------------------------------------------------------

def _generator_state(model) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    import torch

    state: Any = np.random.get_state()  # the legacy tuple: (name, keys, pos, has_gauss, cached)
    name, keys, pos, has_gauss, cached = state
    arrays = {"rng_torch": torch.get_rng_state().numpy().copy(), "rng_numpy_keys": keys.copy()}
    meta = {"numpy": [name, int(pos), int(has_gauss), float(cached)],
            "python": json.loads(json.dumps(random.getstate())),
            "action_space": model.action_space.np_random.bit_generator.state}
    return arrays, meta


def _set_generator_state(model, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    import torch

    torch.set_rng_state(torch.from_numpy(np.asarray(arrays["rng_torch"], dtype=np.uint8)))
    name, pos, has_gauss, cached = meta["numpy"]
    np.random.set_state((name, np.asarray(arrays["rng_numpy_keys"], dtype=np.uint32), pos,
                         has_gauss, cached))
    version, internal, gauss = meta["python"]
    random.setstate((version, tuple(internal), gauss))
    model.action_space.np_random.bit_generator.state = meta["action_space"]


_NORM_FIELDS = ("obs_rms", "ret_rms")
_REPLAY_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones",
                  "timeouts")


def _normalizer_state(normalizer) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    if normalizer is None:
        return {}, {}
    arrays = {"norm_returns": np.asarray(normalizer.returns, dtype=np.float64).copy()}
    meta = {}
    for f in _NORM_FIELDS:
        rms = getattr(normalizer, f)
        arrays[f"norm_{f}_mean"] = np.asarray(rms.mean, dtype=np.float64).copy()
        arrays[f"norm_{f}_var"] = np.asarray(rms.var, dtype=np.float64).copy()
        meta[f] = float(rms.count)
    return arrays, meta


def _set_normalizer_state(normalizer, arrays: dict[str, np.ndarray], meta: dict[str, Any]
                          ) -> None:
    if normalizer is None:
        return
    normalizer.returns = np.asarray(arrays["norm_returns"], dtype=np.float64).copy()
    for f in _NORM_FIELDS:
        rms = getattr(normalizer, f)
        rms.mean = np.asarray(arrays[f"norm_{f}_mean"], dtype=np.float64).copy()
        rms.var = np.asarray(arrays[f"norm_{f}_var"], dtype=np.float64).copy()
        rms.count = float(meta[f])


def _replay_state(model) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """DQN's replay buffer: only its filled part (the preallocated rest is zeros)."""
    buf = getattr(model, "replay_buffer", None)
    if buf is None:
        return {}, {}
    n = buf.buffer_size if buf.full else buf.pos
    arrays = {f"replay_{k}": getattr(buf, k)[:n].copy() for k in _REPLAY_ARRAYS
              if getattr(buf, k, None) is not None}
    return arrays, {"pos": int(buf.pos), "full": bool(buf.full), "n": int(n)}


def _set_replay_state(model, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    buf = getattr(model, "replay_buffer", None)
    if buf is None or not meta:
        return
    n = int(meta["n"])
    for k in _REPLAY_ARRAYS:
        if f"replay_{k}" in arrays:
            getattr(buf, k)[:n] = arrays[f"replay_{k}"]
    buf.pos, buf.full = int(meta["pos"]), bool(meta["full"])


def replay_fill(model) -> int:
    buf = getattr(model, "replay_buffer", None)
    if buf is None:
        return 0
    return int(buf.buffer_size if buf.full else buf.pos)


# ---------------------------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------------------------

class _Loop:
    """What SB3's callback does at each step and rollout: evaluate, write logs, checkpoint."""

    def __init__(self, cfg: RunConfig, run_id: str, store: st.RunStore, env: LoggedEnv,
                 label: str, steps_done: int, wall_s: float):
        self.cfg, self.run_id, self.store, self.env, self.label = cfg, run_id, store, env, label
        assert cfg.agent.sb3 is not None
        self.b = cfg.agent.sb3
        self.last_checkpoint = steps_done
        self.pending_evals: list[dict[str, Any]] = []
        self.wall_s = wall_s
        self._t = time.perf_counter()
        self.model: Any = None
        self.normalizer: Any = None
        self._eval_envs: list = []

    def evaluate(self, steps: int, final: bool) -> None:
        n = self.b.final_eval_starts if final else self.b.eval_starts
        while len(self._eval_envs) < n:
            self._eval_envs.append(build.make_env(self.cfg))
        rows = evaluate(self.model, self.normalizer, self._eval_envs[:n], self.b.eval_trial_seed)
        episodes_done = self.env.episodes_done
        for r in rows:
            r.update(run_id=self.run_id, steps=steps, episodes_done=episodes_done, final=final)
        self.pending_evals += rows
        ends = [r["termination"] for r in rows]
        log.info("%s step %d/%d: %d training episodes; deterministic policy on %d held-out "
                 "starts: success %d, crash %d, lateral %d, timeout %d", self.label, steps,
                 self.b.total_steps, episodes_done, n, ends.count("success"),
                 ends.count("crash"), ends.count("lateral"), ends.count("timeout"))

    def write_logs(self) -> None:
        """Finished episodes (steps file, episode rows) and evaluations, each file atomically."""
        done = self.env.finished
        self.env.finished = []
        # the episode table from the first checkpoint on, empty while no episode has ended: a
        # budget that ends inside the first episode is a COMPLETED run of 0 episodes, not one
        # whose episode table is missing (damage)
        if done or not (self.store.path / st.EPISODES_FILE).exists():
            for table, row in done:  # one step file per episode, as for every run
                self.store.write_episode_steps(int(row["episode"]), table)
            self.store.append_episodes([r for _, r in done])
        self.store.append_evals(self.pending_evals)
        self.pending_evals = []

    def checkpoint(self) -> None:
        steps = int(self.model.num_timesteps)
        self.write_logs()  # logs first, checkpoint last: it marks them done
        buf = io.BytesIO()
        self.model.save(buf)
        arrays: dict[str, np.ndarray] = {"model_zip": np.frombuffer(buf.getvalue(), np.uint8)}
        meta: dict[str, Any] = {"kind": self.cfg.agent.kind}
        for name, (a, m) in (("rng", _generator_state(self.model)),
                             ("normalizer", _normalizer_state(self.normalizer)),
                             ("replay", _replay_state(self.model)),
                             ("env", self.env.state_dict())):
            arrays.update(a)
            meta[name] = m
        episodes_done = self.env.episodes_done
        self.store.save_checkpoint(arrays, meta, {
            "episodes_done": episodes_done, "steps_done": steps, "run_id": self.run_id,
            "next_episode": self.env.next_episode, "seed": self.cfg.seed})
        now = time.perf_counter()
        self.wall_s += now - self._t
        self._t = now
        # a step budget has no episode total: the record counts the episodes done as both
        self.store.write_record(episodes_done=episodes_done, episodes_total=episodes_done,
                                steps_done=steps, wall_s=self.wall_s)
        self.last_checkpoint = steps


def _callback(loop: _Loop):
    from stable_baselines3.common.callbacks import BaseCallback

    class Callback(BaseCallback):
        def _on_training_start(self) -> None:
            if self.model.num_timesteps == 0:
                loop.evaluate(0, final=False)

        def _on_rollout_start(self) -> None:
            steps = int(self.model.num_timesteps)
            if steps and steps - loop.last_checkpoint >= loop.b.checkpoint_every:
                loop.checkpoint()

        def _on_step(self) -> bool:
            raise_if_interrupted()  # a SIGTERM or Ctrl-C its handler raised inside a finaliser
            steps = int(self.model.num_timesteps)
            loop.env.bv_size = replay_fill(self.model)
            if steps % loop.b.eval_every == 0 and steps < loop.b.total_steps:
                loop.evaluate(steps, final=False)
            return True

    return Callback()


def train(cfg: RunConfig, run_id: str, store: st.RunStore, ckpt, label: str) -> None:
    """Train (or resume) one deep-RL run into ``store``; the runner records its status.

    ``ckpt`` is the store's (arrays, meta, progress) of the last checkpoint, or None.
    """
    why = missing_reason()
    if why:
        raise RuntimeError(why)
    import torch

    torch.set_num_threads(1)  # one thread: reproducible, and one core per job as every run
    a, b = cfg.agent, cfg.agent.sb3
    assert b is not None  # config.validate has made sure
    logged = LoggedEnv(build.make_env(cfg), run_id, cfg.seed, cfg.experiment.max_steps)
    venv, normalizer = build.sb3_vec_env(cfg, logged)
    algo = build.sb3_algorithm(a.kind)
    steps_done = int(ckpt[2]["steps_done"]) if ckpt else 0
    if ckpt is None:
        store.truncate_evals(None)  # a fresh start: no evaluation of an earlier attempt stays
        model = algo("MlpPolicy", venv, seed=cfg.seed, device="cpu", verbose=0,
                     **dict(b.hyperparams))
    else:
        if steps_done < b.total_steps:  # the final checkpoint keeps its final evaluation
            store.truncate_evals(steps_done)
        arrays, meta, _ = ckpt
        if meta.get("kind") != a.kind:
            raise st.CheckpointError(f"{store.path}: checkpoint of kind {meta.get('kind')!r}, "
                                     f"run is {a.kind!r}: rerun with --force")
        # force_reset=False keeps the saved last observation: the env goes on mid-episode
        model = algo.load(io.BytesIO(np.asarray(arrays["model_zip"]).tobytes()), env=venv,
                          device="cpu", force_reset=False)
        _set_normalizer_state(normalizer, arrays, meta["normalizer"])
        _set_replay_state(model, arrays, meta["replay"])
        logged.load_state_dict(arrays, meta["env"])
        if logged.bv_size is None:  # an older checkpoint: read the fill off the buffer, less
            # the step stored after the loop's last reading (SB3 stores after the callback)
            buf = getattr(model, "replay_buffer", None)
            logged.bv_size = replay_fill(model) - int(buf is not None and not buf.full
                                                      and buf.pos > 0)
        _set_generator_state(model, arrays, meta["rng"])  # last: loading reseeds
        log.info("%s: resuming at step %d of %d", label, steps_done, b.total_steps)
    store.write_record(episodes_total=int(ckpt[2]["episodes_done"]) if ckpt else 0,
                       steps_total=b.total_steps, steps_done=steps_done)
    build.sb3_quiet(model)  # no SB3-<date> folder outside the run folder
    loop = _Loop(cfg, run_id, store, logged, label, steps_done,
                 float(store.record.get("wall_s") or 0.0))
    loop.model, loop.normalizer = model, normalizer
    remaining = b.total_steps - steps_done
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=_callback(loop),
                    reset_num_timesteps=ckpt is None)
    if ckpt is not None and steps_done >= b.total_steps:
        return  # killed after its final checkpoint (evaluated, committed): only the ending is left
    loop.evaluate(int(model.num_timesteps), final=True)
    loop.checkpoint()  # the trained model stays in the run folder (checkpoint/)
