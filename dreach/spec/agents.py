"""The ``agents`` section: stable-baselines3 agents beside the network in a run whose schedule
changes the arm (docs/adaptation.md). Each learns on the nominal arm, then is driven through the
schedule frozen, or learning online from the first change on."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import (
    Field,
    field_validator,
    model_validator,
)

from .base import SpecModel
from .controller import GOAL_KINDS, JOINT_KINDS, HyperValue, Reward, check_kind_fits

AgentKind = Literal["sac", "ppo", "td3", "sac_her", "td3_her", "tqc_her", "sac_her_joint",
                    "td3_her_joint", "tqc_her_joint"]
AGENT_MODES = ("frozen", "online")
# off-policy kinds whose default n_envs is 4 (dreach.agents.learn.DEFAULTS): their replay buffer
# holds one slot per arm, and an online continuation on the schedule's one arm needs n_envs 1
MULTI_ARM_OFF_POLICY = ("sac", "td3")


class AgentSpec(SpecModel):
    """An agent beside the network: its kind and learning settings (as the ``controller``
    section's; defaults per kind in :data:`dreach.agents.learn.DEFAULTS`), the seeds it learns
    and runs with, and the modes it is driven through the schedule in: ``frozen`` (its weights
    fixed) and ``online`` (SB3's ``learn`` continued on the schedule's arm from the first phase
    that changes it on)."""

    kind: AgentKind
    budget_steps: int = Field(20000, ge=1, le=10**9, description="environment steps to learn for "
                              "on the nominal arm, before the schedule")
    seeds: list[Annotated[int, Field(ge=0, le=2**31 - 1)]] | None = Field(
        None, min_length=1, description="each seeds one agent (SB3, its envs, torch) and names "
        "its rows; default: runs.seeds (a seed's sensor noise is the network's of that seed)")
    modes: list[Literal["frozen", "online"]] = Field(
        default_factory=lambda: list(AGENT_MODES), min_length=1,
        description="frozen: driven with its weights fixed; online: learning from the first "
        "change on")
    n_envs: int | None = Field(None, ge=1, le=256, description="arms stepped together while "
                               "learning on the nominal arm (default per kind)")
    reward: Reward | None = Field(None, description="the env's reward, on the nominal arm and "
                                  "online (from the sensors' readings): as controller.reward")
    episode_steps: int = Field(50, ge=1, le=10**6, description="goal-conditioned kinds: cycles of "
                               "one episode on the nominal arm")
    observe_error: bool = Field(False, description="sac, ppo, td3: the observation also holds each "
                                "joint's error (target - angle) / 180")
    hyper: dict[str, HyperValue] = Field(default_factory=dict, description="hyper-parameters over "
                                         "the kind's defaults")

    @field_validator("seeds", "modes")
    @classmethod
    def _unique(cls, values):
        if values is not None and len(set(values)) != len(values):
            raise ValueError(f"a value is given twice: {values}")
        return values

    @model_validator(mode="after")
    def _fits(self) -> AgentSpec:
        check_kind_fits(self.kind, self.resolved_reward, self.observe_error)
        if "online" in self.modes and self.kind in JOINT_KINDS:
            raise ValueError(f"modes: online for {self.kind} is not offered (its one policy drives "
                             "every joint, and its replay buffer holds one joint's episodes); "
                             "allowed: frozen")
        arms = self.n_envs if self.n_envs is not None else 4 if self.kind in MULTI_ARM_OFF_POLICY else 1
        if "online" in self.modes and self.kind != "ppo" and arms != 1:
            raise ValueError(f"n_envs: online learning continues {self.kind}'s replay buffer on "
                             "the schedule's one arm, so it learns on one arm; allowed: 1"
                             + (" (give n_envs: 1; the kind's default is 4)" if self.n_envs is None
                                else ""))
        return self

    @property
    def resolved_reward(self) -> str:
        """The env's reward: the one given, else the kind's default (sparse for the
        goal-conditioned kinds, dense for the others)."""
        if self.reward is not None:
            return self.reward
        return "sparse" if self.kind in GOAL_KINDS else "dense"

    def controller_fields(self, seed: int) -> dict:
        """The ``controller`` section that learns this agent with ``seed``."""
        return {"kind": self.kind, "budget_steps": self.budget_steps, "seed": int(seed),
                "n_envs": self.n_envs, "reward": self.resolved_reward,
                "episode_steps": self.episode_steps, "observe_error": self.observe_error,
                "hyper": dict(self.hyper)}
