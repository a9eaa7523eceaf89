"""RL agents beside the network through a schedule that changes the arm (the spec's ``agents``,
docs/adaptation.md).

Each agent and seed is one stage of ``dreach run``: the agent learns on the nominal arm
(:func:`dreach.agents.rl.learn`, the training split, ``budget_steps``), then is driven through the
spec's schedule on the same training targets, in the same order, through the same changes of the
arm as the network, by the same loop and row builder:

- ``{kind}_frozen``: its weights fixed throughout (the deterministic action, as it is scored);
- ``{kind}_online``: frozen until the first phase that changes the arm, then SB3's ``learn``
  continued on the schedule's arm (:class:`ScheduleVecEnv`): the same model, optimiser and
  replay buffer, its actions sampled as ``learn`` samples them, one episode per target (ended as
  the loop ends it: reached, timed out or cut by its phase), the reward the env's from the
  sensors' readings (as the network's dopamine is), until the schedule ends.

Nothing inside a stage is checkpointed (a replay buffer, an optimiser and random states would
all have to be): a resumed run starts an interrupted agent stage again, from the same seed, and
writes the same rows.
"""

from __future__ import annotations

import copy
import warnings
from dataclasses import dataclass, field
from functools import partial

import numpy as np

from ..exceptions import SpecError
from ..loop import LoopResult, ReachLoop, closed_loop, planned_targets, train_phases
from ..loop.controllers import ActionController
from ..loop.metrics import dist_deg
from ..runs.stages import Stage
from ..spec import GOAL_KINDS, AgentSpec, ControllerSpec, ExperimentSpec
from .goal import goal_observation, goal_reward
from .learn import box_observation, require_sb3, resolved_hyper
from .rl import AgentController, learn
from .vec import CoreVecEnvMethods


def agent_spec(spec: ExperimentSpec, agent: AgentSpec, seed: int) -> ExperimentSpec:
    """The spec that learns ``agent`` with ``seed`` on the nominal arm: the run's robot, datasets
    and rules, its ``controller`` section the agent's, no changes of the arm, no agents."""
    nominal = [p.model_copy(update={"perturb": []}) for p in spec.schedule]
    return spec.model_copy(update={"controller": ControllerSpec(**agent.controller_fields(seed)),
                                   "agents": [], "schedule": nominal})


def check_agents(spec: ExperimentSpec, extra: bool = True) -> None:
    """Every agent's hyper-parameters and buffer checked (SpecError naming ``agents[i]``'s field),
    and with ``extra`` the rl extra installed, before anything runs (``dreach validate`` checks
    the spec alone: ``extra=False``)."""
    if not spec.agents:
        return
    if extra:
        require_sb3()
    for i, agent in enumerate(spec.agents):
        try:
            resolved_hyper(agent_spec(spec, agent, spec.agent_seeds(agent)[0]))
        except SpecError as exc:
            raise SpecError(str(exc).replace("controller.", f"agents[{i}].", 1)) from None


def check_spec_agents(spec: ExperimentSpec, source: str, extra: bool = True) -> None:
    """An agent controller's settings (an RL ``controller.kind``) and the ``agents`` section
    checked as every command checks them before anything is written: one line, the SpecError's
    text after ``source`` (the spec's file, or ``ExperimentSpec``), as the spec's own errors;
    ``extra``: :func:`check_agents`' (the rl extra installed)."""
    try:
        if spec.learner != "snn":
            resolved_hyper(spec)
        check_agents(spec, extra=extra)
    except SpecError as exc:
        raise SpecError(f"{source}: {exc}") from None


def agent_stages(spec: ExperimentSpec) -> list[Stage]:
    """One stage per agent and seed (agents in the spec's order, seeds ascending)."""
    return [Stage(f"{agent.kind}_seed{seed}", agent.kind, "train", train_phases(spec),
                  drive=partial(_drive, spec, agent, seed))
            for agent in spec.agents for seed in sorted(spec.agent_seeds(agent))]


@dataclass
class AgentRun:
    """What one agent stage did: the loop result, and the policy's parameters (name -> array)
    after learning on the nominal arm, at the change (online) and at the end of each mode."""

    result: LoopResult
    learned: dict[str, np.ndarray] = field(default_factory=dict)
    at_change: dict[str, np.ndarray] = field(default_factory=dict)
    end: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    learn_env_steps: int = 0
    online_env_steps: int = 0
    learn_cpu_s: float = 0.0  # CPU seconds of the learning on the nominal arm (the process's)
    learn_wall_s: float = 0.0


def _drive(spec, agent, seed, arms, targets, recorder, stop, progress=None, costs=None) -> LoopResult:
    """The stage: :func:`run_agent`, a progress bar for its learning and for each mode
    (``progress``: :func:`dreach.runs.stages._progress`'s signature, None: none), its learning's
    costs added to ``costs``."""
    run = run_agent(spec, agent, seed, arms[0], targets, recorder, stop,
                    label=f"{agent.kind}_seed{seed}", progress=progress)
    if costs is not None:
        costs.update(learn_env_steps=run.learn_env_steps, learn_cpu_s=round(run.learn_cpu_s, 3),
                     learn_wall_s=round(run.learn_wall_s, 3),
                     online_env_steps=run.online_env_steps)
    return run.result


def _bar(progress, total, label, unit="targets"):
    """(on_step, close) of a progress bar, or of none."""
    return progress(total, label, unit) if progress is not None else (None, lambda: None)


def policy_params(model) -> dict[str, np.ndarray]:
    """A copy of the policy's parameters (actor and critics), name -> float array."""
    return {k: v.detach().cpu().numpy().copy() for k, v in model.policy.state_dict().items()}


def run_agent(spec: ExperimentSpec, agent: AgentSpec, seed: int, arm, targets, recorder,
              stop=None, label: str = "agent", progress=None) -> AgentRun:
    """Learn ``agent`` with ``seed`` on the nominal arm, then drive it through the schedule in
    each of its modes on ``arm`` (its rows to ``recorder``, run label ``seed``); ``progress``:
    a bar per part, named ``label`` and the part (see :func:`_drive`)."""
    aspec = agent_spec(spec, agent, seed)
    on_step, close = _bar(progress, aspec.controller.budget_steps, f"{label} learning",
                          "env steps")
    try:
        learned = learn(aspec, targets, stop=stop,
                        on_step=None if on_step is None else lambda n: on_step(n, 0))
    finally:
        close()
    run = AgentRun(LoopResult(interrupted=True, clean=False), learn_env_steps=learned.env_steps,
                   learn_cpu_s=learned.cpu_s, learn_wall_s=learned.wall_s)
    if learned.interrupted:
        return run
    model = learned.model
    run.learned = policy_params(model)
    phases = train_phases(spec)
    if "frozen" in agent.modes:
        view = AgentController.for_spec(model, aspec, arm)
        view.name = f"{agent.kind}_frozen"
        loop = ReachLoop(view, [arm], spec.robot.dof, targets, phases, spec.metrics, [seed],
                         recorder, spec.loop)
        loop.reset()
        on_step, close = _bar(progress, planned_targets(phases, 1), f"{label} frozen")
        try:
            res = closed_loop(loop, stop=stop, on_step=on_step)
        finally:
            close()
        run.end["frozen"] = policy_params(model)
        if res.interrupted:
            return run
    if "online" in agent.modes:
        first = next(i for i, p in enumerate(spec.schedule) if p.perturb)
        on_step, close = _bar(progress, planned_targets(phases, 1), f"{label} online")
        try:
            done, run.online_env_steps = _online(model, aspec, spec, seed, arm, targets, phases,
                                                 first, recorder, stop, run, on_step)
        finally:
            close()
        run.end["online"] = policy_params(model)
        if not done:
            return run
    run.result = LoopResult(interrupted=False)
    return run


def _online(model, aspec: ExperimentSpec, spec: ExperimentSpec, seed: int, arm, targets, phases,
            first: int, recorder, stop, run: AgentRun, on_step=None) -> tuple[bool, int]:
    """The online mode: frozen through the phases before ``first``, then ``learn`` continued on
    the rest of the schedule. Returns (the schedule ended, environment steps learned online);
    ``on_step(targets done, cycle)`` after every cycle (progress)."""
    require_sb3()
    # deferred: stable-baselines3 is the optional rl extra
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.utils import set_random_seed

    kind = aspec.controller.kind
    view = AgentController.for_spec(model, aspec, arm)
    view.name = f"{kind}_online"
    loop = ReachLoop(view, [arm], spec.robot.dof, targets, phases, spec.metrics, [seed], recorder,
                     spec.loop)
    loop.reset()
    sched = loop.state.schedule
    done_before = len(recorder.targets)

    def tick() -> None:
        if on_step is not None:
            on_step(len(recorder.targets) - done_before, int(loop.state.step))

    while not loop.finished and not stop and sched.phase_ix[0] < first:
        loop.step()
        tick()
    run.at_change = policy_params(model)
    if stop or loop.finished:
        return loop.finished and not stop, 0
    actions = ActionController(1, spec.robot.dof)
    actions.name = view.name
    loop.controller = actions
    env = _schedule_env_class()(loop, actions, model.observation_space, model.action_space,
                                kind in GOAL_KINDS, aspec.controller.observe_error,
                                aspec.controller.reward, float(spec.metrics.reach_deg))
    _attach(model, env)
    set_random_seed(seed)  # the online learning's random numbers: keyed by the agent's seed alone
    start_steps = int(model.num_timesteps)

    class UntilScheduleEnds(BaseCallback):
        def _on_step(self) -> bool:
            tick()
            return not (loop.finished or stop)

    model.learn(total_timesteps=_bound_steps(phases[first:], spec), callback=UntilScheduleEnds(),
                reset_num_timesteps=False)
    return loop.finished and not stop, int(model.num_timesteps) - start_steps


def _bound_steps(phases, spec: ExperimentSpec) -> int:
    """At most the cycles the phases can take (every target timing out), plus one."""
    timeout = int(spec.metrics.timeout_steps)
    return 1 + sum(p.steps if p.steps is not None else p.targets * timeout for p in phases)


def _attach(model, env) -> None:
    """``model`` continues on ``env``: behind a copy of its observation normalisation (PPO), its
    rollout buffer sized for one arm (it learned with several), a HER buffer's last episode ended
    and its rewards recomputed by ``env``."""
    # deferred: stable-baselines3 is the optional rl extra
    from stable_baselines3 import HerReplayBuffer
    from stable_baselines3.common.vec_env import VecNormalize, unwrap_vec_normalize

    old = unwrap_vec_normalize(model.get_env()) if model.get_env() is not None else None
    venv = env
    if old is not None:
        venv = VecNormalize(env, training=True, norm_obs=old.norm_obs, norm_reward=old.norm_reward,
                            clip_obs=old.clip_obs, clip_reward=old.clip_reward, gamma=old.gamma,
                            epsilon=old.epsilon)
        venv.obs_rms, venv.ret_rms = copy.deepcopy(old.obs_rms), copy.deepcopy(old.ret_rms)
    if model.n_envs == venv.num_envs:
        model.set_env(venv)
    else:  # PPO learned on several arms: its next rollouts are the one arm's
        model.env, model.n_envs, model._last_obs = venv, venv.num_envs, None
        model._vec_normalize_env = unwrap_vec_normalize(venv)
        model.rollout_buffer = model.rollout_buffer_class(
            model.n_steps, model.observation_space, model.action_space, device=model.device,
            gamma=model.gamma, gae_lambda=model.gae_lambda, n_envs=venv.num_envs,
            **model.rollout_buffer_kwargs)
    buffer = getattr(model, "replay_buffer", None)
    if isinstance(buffer, HerReplayBuffer):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # SB3 warns that it ends the last episode: it should
            buffer.truncate_last_trajectory()
        buffer.env = None
        buffer.set_env(venv)


_SCHEDULE_ENV = None


def _schedule_env_class():
    global _SCHEDULE_ENV
    if _SCHEDULE_ENV is not None:
        return _SCHEDULE_ENV
    # deferred: stable-baselines3 is the optional rl extra
    from stable_baselines3.common.vec_env import VecEnv

    class ScheduleVecEnv(CoreVecEnvMethods, VecEnv):
        """The one arm of a run's schedule as an SB3 VecEnv of one env, over the run's own
        :class:`~dreach.loop.ReachLoop` (its phases, changes, targets and rows). An episode is a
        target as the loop ends it: reached (terminated; for the goal-conditioned kinds a
        truncation, as on the nominal arm), timed out or cut by its phase (truncated, its last
        observation in ``info["terminal_observation"]``); the next target starts where the arm
        is. Observation and reward come from the sensors' readings: ``dense`` −mean distance /
        180, ``towards`` the share of joints whose distance shrank, ``sparse`` (goal kinds) −1
        unless the mean distance is under ``reach_deg``."""

        def __init__(self, loop: ReachLoop, actions: ActionController, obs_space, act_space,
                     goal: bool, observe_error: bool, reward: str, reach_deg: float) -> None:
            self.loop, self.actions = loop, actions
            self.core = None  # the loop and its arm belong to the run: close() leaves them open
            self.goal, self.observe_error = goal, observe_error
            self.reward_kind, self.reach_deg = reward, reach_deg
            self.dof = loop.dof
            self.max_step_deg = np.asarray(loop.arms[0].joint_step_deg, dtype=np.float64)[:self.dof]
            self.render_mode = None
            space = obs_space["observation"] if goal else obs_space
            self._low, self._high = space.low, space.high
            super().__init__(1, obs_space, act_space)
            self._actions = np.zeros((1, self.dof))

        def close(self):
            pass

        def _obs(self, read_deg: np.ndarray, target_deg: np.ndarray):
            if self.goal:
                return goal_observation(read_deg, target_deg, self._low, self._high)
            return box_observation(read_deg, target_deg, self._low, self._high, self.observe_error)

        def compute_reward(self, achieved_goal, desired_goal, info) -> np.ndarray:
            """HER's reward of achieved and desired goals (:func:`~dreach.agents.goal.goal_reward`)."""
            return goal_reward(achieved_goal, desired_goal, self.reach_deg,
                               self.reward_kind).astype(np.float32)

        def reset(self):
            # the schedule goes on where it is: learning continues, the arm is not reset
            return self._obs(self.loop.sensed(), self.loop.state.target_full[:, :self.dof])

        def step_async(self, actions):
            self._actions = np.clip(np.asarray(actions, dtype=np.float64).reshape(1, -1), -1.0, 1.0)

        def step_wait(self):
            loop, st, dof = self.loop, self.loop.state, self.dof
            sched = st.schedule
            target = st.target_full[:, :dof].copy()
            before = dist_deg(loop.sensed(), target)
            phase, cycle = sched.phase_ix.copy(), sched.steps_in_phase.copy()
            self.actions.set_action(self._actions * self.max_step_deg)
            _, _, terminated, truncated, _ = loop.step()
            # what the sensors read after the move (the reading the loop's reward compares)
            read = loop.changes.sense(st.q[:, :dof].copy(), phase, np.asarray(loop.seeds), cycle + 1)
            obs = self._obs(read, target)
            if self.goal:
                reward = self.compute_reward(obs["achieved_goal"], obs["desired_goal"], None)
            elif self.reward_kind == "towards":
                reward = (dist_deg(read, target) < before - 1e-9).mean(axis=1).astype(np.float32)
            else:
                reward = (-dist_deg(read, target).mean(axis=1) / 180.0).astype(np.float32)
            done = terminated | truncated
            infos = [{}]
            if done[0]:
                last = {k: v[0].copy() for k, v in obs.items()} if self.goal else obs[0].copy()
                infos[0]["terminal_observation"] = last
                infos[0]["TimeLimit.truncated"] = bool(self.goal or not terminated[0])
                if not loop.finished:
                    obs = self.reset()
            return obs, reward, done, infos

    _SCHEDULE_ENV = ScheduleVecEnv
    return ScheduleVecEnv
