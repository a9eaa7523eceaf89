"""The closed loop as an object: schedule (phases, targets, counters), controllers (snn, ik,
outside actions), the loop itself (:class:`ReachLoop`: reset / step) and pacing."""

from .controllers import ActionController, Controller, IKController, SNNController, StepOut
from .loop import LoopResult, ReachLoop, closed_loop, target_row
from .pacing import Pacer
from .perturb import ArmChanges, Perturbation
from .schedule import (
    LoopState,
    Phase,
    Schedule,
    eval_phase,
    frozen_phases,
    planned_targets,
    train_phases,
)

__all__ = ["ActionController", "ArmChanges", "Controller", "IKController", "LoopResult", "LoopState", "Pacer",
           "Perturbation", "Phase", "ReachLoop", "SNNController", "Schedule", "StepOut", "closed_loop", "eval_phase",
           "frozen_phases", "planned_targets", "target_row", "train_phases"]
