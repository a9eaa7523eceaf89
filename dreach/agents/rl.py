"""Reinforcement-learning agents (stable-baselines3: SAC, PPO, TD3) on ``dreach/Reach-v0``, scored
as controllers by the same loop and row builder as the spiking networks.

An agent learns on the spec's training split: each episode one target drawn uniformly from it,
the arm starting where the last episode left it (a run's consecutive targets do so in the test),
``controller.n_envs`` arms stepped together in one numpy pass (:class:`~dreach.agents.learn.TrainVecEnv`). It is then
frozen and drives a :class:`~dreach.loop.ReachLoop` on the test targets through
:class:`AgentController`: its deterministic action (a share of the speed limit per cycle) times
the limit is each joint's Δθ, so its ``targets.csv`` rows come from the very code that scores the
SNN and the IK controller.

Reproducible from spec and seed: SB3 is seeded with ``controller.seed`` (Python, numpy, torch),
the envs draw targets from ``numpy.random.default_rng(seed)``, torch runs on the CPU with one
thread and ``torch.use_deterministic_algorithms(True)``. "Environment steps used to learn" counts
every arm's cycles; CPU seconds are ``time.process_time()`` of the learning process.

Needs the ``rl`` extra (``pip install 'dreach[rl]'``); without it a one-line error says so.

The agent and its training envs are :mod:`.learn`; an agent's file :mod:`.agent_file`; this
module learns, scores an agent as a controller and runs the commands.
"""

from __future__ import annotations

import io
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..exceptions import SpecError, WeightsError
from ..files.io import (
    atomic_open,
    package_versions,
    write_json_atomic,
    write_text_atomic,
)
from ..files.outdir import OutputDir
from ..files.signals import StopFlag
from ..loop import eval_phase
from ..loop.build import command_targets, input_files, make_arms
from ..loop.controllers import StepOut
from ..loop.results import TARGET_COLUMNS, csv_header, csv_rows, summarize_targets, write_csv
from ..runs.experiment import ExperimentResult, spec_sha256
from ..runs.stages import MemorySink, Stage, run_stages
from ..spec import GOAL_KINDS, JOINT_KINDS, ExperimentSpec, resolved_yaml
from .agent_file import AGENT_FILE, agent_bytes, check_agent_fits, load_agent
from .goal import goal_observation, goal_spaces
from .learn import (
    agent_box,
    box_observation,
    make_model,
    make_train_env,
    normalize_obs,
    normalized_env,
    obs_norm,
    require_sb3,
    resolved_hyper,
)


@dataclass
class Snapshot:
    """The agent as it was after ``env_steps`` environment steps and ``cpu_s`` CPU seconds of
    learning (``agent``: the bytes of its agent file, see :func:`agent_bytes`)."""

    env_steps: int
    cpu_s: float
    agent: bytes


@dataclass
class LearnResult:
    """A learned agent, what it cost, its training episodes' rows and its snapshots."""

    model: object
    env_steps: int
    cpu_s: float
    wall_s: float
    train_rows: pd.DataFrame
    snapshots: list[Snapshot] = field(default_factory=list)
    interrupted: bool = False


def learn(spec: ExperimentSpec, train_targets, snapshots: tuple[int, ...] = (), stop=None,
          on_step: Callable[[int], None] | None = None) -> LearnResult:
    """Train the spec's agent for ``controller.budget_steps`` environment steps on
    ``train_targets``; keep the agent as it was at each of ``snapshots`` (steps, ascending;
    each taken at the first step count at or past it). A truthy ``stop`` (a signal) ends
    learning after the current step (``interrupted`` in the result); ``on_step(env_steps)``
    after every step of the envs (progress)."""
    _, torch = require_sb3()
    # deferred: stable-baselines3 and torch are the optional rl extra
    from stable_baselines3.common.callbacks import BaseCallback

    n_envs, _ = resolved_hyper(spec)
    ctl = spec.controller
    raw_env = make_train_env(spec, train_targets, n_envs, ctl.seed, ctl.reward)
    env = normalized_env(spec, raw_env)
    model = make_model(spec, env)
    want = sorted(int(s) for s in snapshots if 0 < s <= ctl.budget_steps)
    taken: list[Snapshot] = []
    cpu0, wall0 = time.process_time(), time.perf_counter()

    class Keep(BaseCallback):
        def _on_step(self) -> bool:
            while want and self.num_timesteps >= want[0]:
                want.pop(0)
                taken.append(Snapshot(int(self.num_timesteps), time.process_time() - cpu0,
                                      agent_bytes(self.model, spec)))
            if on_step is not None:
                on_step(int(self.num_timesteps))
            return not stop

    try:
        model.learn(total_timesteps=ctl.budget_steps, callback=Keep())
    finally:
        env.close()
    cpu_s, wall_s = time.process_time() - cpu0, time.perf_counter() - wall0
    rows = pd.DataFrame(raw_env.rows)
    if not rows.empty:
        rows["controller"], rows["seed"], rows["phase"] = ctl.kind, ctl.seed, "train"
        rows["reward"] = ctl.reward
    rows = rows.reindex(columns=TARGET_COLUMNS) if not rows.empty else pd.DataFrame(columns=TARGET_COLUMNS)
    return LearnResult(model, int(model.num_timesteps), cpu_s, wall_s, rows, taken,
                       interrupted=bool(stop) or model.num_timesteps < ctl.budget_steps)


class AgentController:
    """A frozen SB3 agent as a loop controller: the observation of dreach/Reach-v0 (or of its
    goal view, :mod:`.goal`) built from the loop's angles and targets, the policy's deterministic
    action, Δθ = action · speed limit. A per-joint agent's one policy is applied to every joint,
    each seeing only its own angle and target."""

    def __init__(self, model, name: str, max_step_deg: np.ndarray, obs_low: np.ndarray,
                 obs_high: np.ndarray, goal: bool = False, per_joint: bool = False,
                 observe_error: bool = False) -> None:
        self.model, self.name = model, name
        model.policy.set_training_mode(False)
        self.max_step_deg = np.asarray(max_step_deg, dtype=np.float64)
        self.low, self.high = obs_low, obs_high
        self.goal, self.per_joint, self.observe_error = goal, per_joint, observe_error
        self.norm = obs_norm(model)  # PPO's observation normalisation, as it learned with it

    @classmethod
    def for_spec(cls, model, spec: ExperimentSpec, arm) -> AgentController:
        dof, ctl = spec.robot.dof, spec.controller
        step = np.asarray(arm.joint_step_deg, dtype=np.float64)[:dof]
        if ctl.kind in GOAL_KINDS:
            obs_space, _ = goal_spaces(arm.lower_deg[:dof], arm.upper_deg[:dof], ctl.kind in JOINT_KINDS)
            box = obs_space["observation"]
            return cls(model, ctl.kind, step, box.low, box.high, goal=True,
                       per_joint=ctl.kind in JOINT_KINDS)
        space = agent_box(arm.lower_deg[:dof], arm.upper_deg[:dof], ctl.observe_error)
        return cls(model, ctl.kind, step, space.low, space.high, observe_error=ctl.observe_error)

    def observation(self, angle_deg: np.ndarray, target_deg: np.ndarray):
        if self.goal:
            if self.per_joint:  # every (run, joint) one row of the shared policy's batch
                angle_deg, target_deg = angle_deg.reshape(-1, 1), target_deg.reshape(-1, 1)
            return goal_observation(angle_deg, target_deg, self.low, self.high)
        return normalize_obs(box_observation(angle_deg, target_deg, self.low, self.high,
                                             self.observe_error), self.norm)

    def action(self, obs) -> np.ndarray:
        """(B, n) actions in [-1, 1]: ``model.predict(obs, deterministic=True)`` without its
        per-call overhead (the policy's own forward pass, then the same clip to the action box;
        the box is [-1, 1], so a squashed policy's unscaling is the identity)."""
        # deferred: stable-baselines3 and torch are the optional rl extra
        import torch

        with torch.no_grad():
            if isinstance(obs, dict):
                tensor = {k: torch.as_tensor(v) for k, v in obs.items()}
                n = next(iter(obs.values())).shape[0]
            else:
                tensor, n = torch.as_tensor(obs), obs.shape[0]
            act = self.model.policy._predict(tensor, deterministic=True)
        return np.clip(act.cpu().numpy().astype(np.float64).reshape(n, -1), -1.0, 1.0)

    def step(self, active, angle_deg, target_deg, reward_up, reward_down, plastic,
             keep_traces=None) -> StepOut:
        """The agent's move for every active run (no learning)."""
        act = self.action(self.observation(angle_deg, target_deg))
        delta = act.reshape(angle_deg.shape) * self.max_step_deg
        delta = np.where(np.asarray(active, dtype=bool)[:, None], delta, 0.0)
        zeros = np.zeros_like(delta)
        return StepOut(delta, zeros.astype(np.int64), zeros.astype(np.int64), zeros, zeros, zeros)


def score_agent(spec: ExperimentSpec, model, test_targets) -> pd.DataFrame:
    """The agent frozen on ``test_targets`` by the spec's reach rules: the targets.csv rows (one
    run, seed ``controller.seed``), through the evaluation phase of ``dreach evaluate``."""
    seeds = [spec.controller.seed]
    arms = make_arms(spec, 1)
    try:
        ctrl = AgentController.for_spec(model, spec, arms[0])
        stage = Stage("test", spec.controller.kind, "test", [eval_phase(spec, len(test_targets), "frozen")],
                      agent=ctrl)
        sink = MemorySink(seeds=seeds, dof=spec.robot.dof)
        run_stages(spec, [stage], None, arms, {"test": test_targets}, seeds, sink, log_steps=False)
    finally:
        for arm in arms:
            arm.close()
    return sink.targets["test"].reset_index(drop=True)


def execute(spec: ExperimentSpec, out_dir: Path | None, command: str, weights=None,
            learning: str | None = None, resume: bool = False, overwrite: bool = False,
            make_datasets: bool = False, **_ignored):
    """``train`` / ``evaluate`` / ``run`` for a spec whose ``controller.kind`` is an RL agent.

    train: learn, write ``agent.zip`` (beside where the SNN's ``weights.npz`` goes) and the
    training episodes' rows; evaluate: score ``weights`` (an ``agent.zip``) frozen on the test
    targets, with the IK baseline if ``evaluation.baseline``; run: both. ``targets.csv``,
    ``spec.resolved.yaml``, ``learn.json`` (steps, CPU seconds) and the manifest as for the SNN;
    ``--resume`` is refused (an agent's learning is not checkpointed mid-way).
    """
    start = time.perf_counter()
    kind = spec.controller.kind
    if resume:
        raise SpecError(f"controller.kind: {kind}: --resume is not possible for an RL agent (its "
                        "learning is not checkpointed mid-way); start again with --overwrite")
    if command != "train" and (learning or spec.evaluation.learning) == "online":
        raise SpecError(f"evaluation.learning: online; an RL agent ({kind}) is scored frozen; "
                        "allowed: frozen")
    resolved_hyper(spec)
    require_sb3()
    do_train, do_eval = command in ("train", "run"), command in ("evaluate", "run")
    split_targets = command_targets(spec, command, make_datasets)
    model = None
    if command == "evaluate":
        if weights is None or isinstance(weights, dict):
            raise WeightsError(f"--weights: controller.kind {kind} is scored from an {AGENT_FILE} "
                               "(what `dreach train` writes), not SNN weights")
        model = weights if hasattr(weights, "policy") else load_agent(spec, weights)
        check_agent_fits(model, spec, str(weights))
    out = None
    if out_dir is not None:
        agent_in = weights if isinstance(weights, (str, Path)) else None
        out = OutputDir.claim(out_dir, command, spec_sha256(spec), overwrite=overwrite,
                              planned=("targets.csv", AGENT_FILE, "spec.resolved.yaml", "learn.json"),
                              inputs=(agent_in, *input_files(spec)), resumable=False)
    try:
        frames, info, interrupted = [], {}, False
        with StopFlag() as stop:
            if do_train:
                res = learn(spec, split_targets["train"], stop=stop)
                model, interrupted = res.model, res.interrupted
                frames.append(res.train_rows)
                info = {"env_steps": res.env_steps, "cpu_s": round(res.cpu_s, 3),
                        "wall_s": round(res.wall_s, 3)}
                if out is not None and not interrupted:
                    with atomic_open(out.path(AGENT_FILE), "wb") as fh:
                        fh.write(agent_bytes(model, spec))
            if do_eval and not interrupted:
                seeds = [spec.controller.seed]
                phase = eval_phase(spec, len(split_targets["test"]), "frozen")
                arms = make_arms(spec, 1)
                try:
                    stages = [Stage("test", kind, "test", [phase],
                                    agent=AgentController.for_spec(model, spec, arms[0]))]
                    if spec.evaluation.baseline:
                        stages.append(Stage("ik", "ik", "test", [phase]))
                    sink = MemorySink(seeds=seeds, dof=spec.robot.dof)
                    _, cut = run_stages(spec, stages, None, arms, split_targets, seeds, sink, stop=stop,
                                        log_steps=False)
                finally:
                    for arm in arms:
                        arm.close()
                interrupted = cut is not None
                frames += [sink.targets[s.name] for s in stages if s.name in sink.targets]
        frames = [f for f in frames if not f.empty]
        targets = (pd.concat(frames, ignore_index=True) if frames
                   else pd.DataFrame(columns=TARGET_COLUMNS)).reindex(columns=TARGET_COLUMNS)
        if out is not None:
            write_csv(targets, out.path("targets.csv"))
            write_text_atomic(out.path("spec.resolved.yaml"), resolved_yaml(spec))
            n_envs, hyper = resolved_hyper(spec)
            write_json_atomic(out.path("learn.json"), {
                "controller": kind, "seed": spec.controller.seed, "n_envs": n_envs, "hyper": hyper,
                "budget_steps": spec.controller.budget_steps, **info,
                "versions": package_versions("dreach", "stable-baselines3", "torch", "numpy")})
            out.update(status="interrupted" if interrupted else "complete",
                       wall_s=round(time.perf_counter() - start, 3))
            targets = pd.read_csv(out.root / "targets.csv")
        else:  # the values the file would hold (its float format), as for the SNN in memory
            targets = pd.read_csv(io.StringIO(csv_header(TARGET_COLUMNS) + csv_rows(targets)))
    finally:
        if out is not None:
            out.release()
    result = ExperimentResult(out.root if out is not None else None, targets, summarize_targets(targets),
                              interrupted, time.perf_counter() - start,
                              signum=(stop.signum or 2) if interrupted else None, agent=model)
    return result
