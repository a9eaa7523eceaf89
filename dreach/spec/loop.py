"""The ``loop`` section: the closed loop's rules that are not the network's (reward grading, when
a joint rests), with the defaults of ``network.preset``."""

from __future__ import annotations

from typing import Any

from pydantic import (
    Field,
)

from .base import SpecModel, StepCount
from .network import DEFAULT_PRESET, LOOP_KEYS_ONCE_IN_NETWORK, LOOP_PRESETS, deep_merge


class LoopSpec(SpecModel):
    """Rules of the closed loop that are not the network's: how a reward is graded and when a
    joint stops learning. Weights trained under one setting are the same network's weights under
    another. Defaults come from ``network.preset`` (``LOOP_PRESETS``)."""

    reward_scale_deg: float | None = Field(
        None, gt=0.0,
        description="graded reward: a rewarded move's dopamine level is min(1, |change of the "
        "joint's distance| / this); None: every rewarded move the full level (binary)",
    )
    rest_after_hold_steps: StepCount | None = Field(
        None, strict=True,
        description="a joint whose own hold count (the reach rules of metrics applied to that "
        "joint's distance alone) reaches this many steps, or whose own reach completes, stops "
        "learning until its run's next target or phase, even if it leaves its target "
        "meanwhile; None: every joint learns throughout",
    )


def move_loop_keys(data: Any) -> Any:
    """A spec mapping with ``network``'s old loop keys moved to ``loop`` and the preset's loop
    defaults filled in (a value written in the spec wins); a key given in both places is an error
    naming both."""
    if not isinstance(data, dict):
        return data
    net, loop = data.get("network"), data.get("loop")
    if not isinstance(net, dict) or not (loop is None or isinstance(loop, dict)):
        return data
    loop, net = dict(loop or {}), dict(net)
    for key in LOOP_KEYS_ONCE_IN_NETWORK:
        if key in net:
            if key in loop:
                raise ValueError(f"network.{key} and loop.{key} both given; {key} is a loop rule "
                                 f"now: give it once, as loop.{key}")
            loop[key] = net.pop(key)
    preset = net.get("preset", DEFAULT_PRESET)
    if isinstance(preset, str) and preset in LOOP_PRESETS:
        loop = deep_merge(LOOP_PRESETS[preset], loop)
    return {**data, "network": net, "loop": loop}


