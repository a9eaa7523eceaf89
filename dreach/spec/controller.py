"""The ``controller`` section: the spiking networks (the default) or a stable-baselines3 agent."""

from __future__ import annotations

from typing import Literal

from pydantic import (
    Field,
)

from .base import SpecModel

RL_KINDS = ("sac", "ppo", "td3")
HyperValue = float | int | str | bool | list[int]


class ControllerSpec(SpecModel):
    """Which controller learns: the paper's spiking networks (``snn``, the default) or a
    stable-baselines3 agent on ``dreach/Reach-v0`` (``sac``, ``ppo``, ``td3``; the ``rl`` extra).
    An agent learns for ``budget_steps`` environment steps on the training split and is scored
    frozen on the test targets; defaults: :data:`dreach.agents.learn.DEFAULTS` (docs/rl.md)."""

    kind: Literal["snn", "sac", "ppo", "td3"] = "snn"
    budget_steps: int = Field(20000, ge=1, le=10**9, description="environment steps to learn for")
    seed: int = Field(0, ge=0, le=2**31 - 1, description="seeds the agent, its envs and torch")
    n_envs: int | None = Field(None, ge=1, le=256, description="arms stepped together while "
                               "learning (default per kind)")
    reward: Literal["towards", "dense"] = Field("dense", description="the env's reward while "
                                                "learning (scoring is by the reach rules)")
    hyper: dict[str, HyperValue] = Field(default_factory=dict, description="the agent's "
                                         "hyper-parameters over the kind's defaults")


