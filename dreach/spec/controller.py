"""The ``controller`` section: the spiking networks (the default) or a stable-baselines3 agent."""

from __future__ import annotations

from typing import Literal

from pydantic import (
    Field,
    model_validator,
)

from .base import SpecModel

# Goal-conditioned agents (hindsight experience replay on the goal view of the env): SAC, TD3 and
# TQC on the whole arm, and each as one shared per-joint policy (``_joint``: the network's
# information structure, one sub-controller per joint that sees only that joint).
HER_KINDS = ("sac_her", "td3_her", "tqc_her")
JOINT_KINDS = ("sac_her_joint", "td3_her_joint", "tqc_her_joint")
GOAL_KINDS = HER_KINDS + JOINT_KINDS
RL_KINDS = ("sac", "ppo", "td3") + GOAL_KINDS
HyperValue = float | int | str | bool | list[int]
Kind = Literal["snn", "sac", "ppo", "td3", "sac_her", "td3_her", "tqc_her", "sac_her_joint",
               "td3_her_joint", "tqc_her_joint"]
Reward = Literal["towards", "dense", "sparse"]


class ControllerSpec(SpecModel):
    """Which controller learns: the paper's spiking networks (``snn``, the default) or a
    stable-baselines3 agent on ``dreach/Reach-v0`` (``sac``, ``ppo``, ``td3``; with hindsight
    experience replay on the goal view ``sac_her``, ``td3_her``, ``tqc_her`` and their per-joint
    ``_joint`` forms; the ``rl`` extra). An agent learns for ``budget_steps`` environment steps on
    the training split and is scored frozen on the test targets; defaults:
    :data:`dreach.agents.learn.DEFAULTS` (docs/rl.md)."""

    kind: Kind = "snn"
    budget_steps: int = Field(20000, ge=1, le=10**9, description="environment steps to learn for")
    seed: int = Field(0, ge=0, le=2**31 - 1, description="seeds the agent, its envs and torch")
    n_envs: int | None = Field(None, ge=1, le=256, description="arms stepped together while "
                               "learning (default per kind)")
    reward: Reward = Field("dense", description="the env's reward while learning (scoring is "
                                  "by the reach rules): towards or dense (default) for sac, ppo, "
                                  "td3; sparse (default) or dense for the goal-conditioned kinds")
    episode_steps: int = Field(50, ge=1, le=10**6, description="goal-conditioned kinds: cycles of "
                               "one training episode (success without the hold; the arm keeps its "
                               "pose into the next)")
    observe_error: bool = Field(False, description="sac, ppo, td3: the observation also holds each "
                                "joint's error (target - angle) / 180")
    hyper: dict[str, HyperValue] = Field(default_factory=dict, description="the agent's "
                                         "hyper-parameters over the kind's defaults")

    @model_validator(mode="before")
    @classmethod
    def _default_reward(cls, data):
        if isinstance(data, dict) and data.get("reward") is None:
            data = {**data, "reward": "sparse" if data.get("kind") in GOAL_KINDS else "dense"}
        return data

    @model_validator(mode="after")
    def _kind_fits(self) -> ControllerSpec:
        check_kind_fits(self.kind, self.reward, self.observe_error)
        return self


def check_kind_fits(kind: str, reward: str, observe_error: bool) -> None:
    """ValueError naming the field if an agent's reward or observation does not fit its kind."""
    goal = kind in GOAL_KINDS
    if goal and reward not in ("sparse", "dense"):
        raise ValueError(f"reward: {reward} for {kind}; allowed: sparse, dense (a goal "
                         "reward HER can recompute for a relabelled goal)")
    if not goal and reward == "sparse":
        raise ValueError(f"reward: sparse for {kind}; allowed: towards, dense (sparse is for "
                         f"the goal-conditioned kinds: {', '.join(GOAL_KINDS)})")
    if goal and observe_error:
        raise ValueError(f"observe_error: true for {kind}; allowed: false (a relabelled goal "
                         "would leave the observed error stale; the policy sees the goal itself)")
