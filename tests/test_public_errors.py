"""Every public callable of ``dreach.__all__`` answers bad input with a one-line DreachError.

Each case is a call that works (a tiny spec, the UR5, a trained one-joint network); the test
replaces one argument at a time by each of a list of bad values and calls again: the call must
either succeed (a value that happens to be allowed) or raise a :class:`dreach.DreachError`
subclass whose message is one line. Any other exception (TypeError, numpy's ValueError,
AttributeError, pydantic's ValidationError) fails the test.

Out of scope here, pinned by their own tests: the contents of weight arrays (NaN, above w_max),
an env's ``step`` actions and ``reset`` options of ``ReachEnv``, and a dataset sidecar's robot
against the spec's.
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest
from tiny import tiny_spec

import dreach

BAD = [None, "", "nonsense", -1, 0, 1.5, -1e308, math.nan, math.inf, 10**30, True, [], [[1, 2], [3]],
       {}, {"x": 1}, object(), b"\x00", np.zeros((2, 2, 2))]

# not callables a user calls with input: the version string, the error classes, and the result
# type (built by the commands, read by the user)
NOT_CALLED = {"__version__", "ExperimentResult"}


@pytest.fixture(scope="module")
def spec():
    return dreach.load_spec(tiny_spec(seeds=[5]))


@pytest.fixture(scope="module")
def weights(spec):
    return dreach.train(spec).weights


@pytest.fixture(scope="module")
def weights_file(weights, tmp_path_factory):
    path = tmp_path_factory.mktemp("w") / "weights.npz"
    np.savez(path, **weights)
    return path


@pytest.fixture(scope="module")
def ur5_pose():
    return dreach.fk_world("ur5", np.array([10.0, -40.0, 60.0, -20.0, 30.0, 5.0]))


def _cases(spec, weights, ur5_pose, weights_file) -> dict[str, tuple]:
    """name -> (callable, good keyword arguments, the arguments to spoil)."""
    targets = dreach.TargetSet.from_joints("ur5", [[10.0, 0, 0, 0, 0, 0]])
    policy = dreach.SNNPolicy.from_weights(weights)
    loop = dreach.ReachLoop.from_spec(spec, weights=weights)
    loop.reset()
    q6 = np.zeros(6)
    return {
        "load_spec": (dreach.load_spec, {"source": tiny_spec(seeds=[5]), "base_dir": "."}, None),
        "ExperimentSpec": (dreach.ExperimentSpec, {"name": "x"}, ["name", "robot", "network",
                                                                  "schedule", "runs", "metrics"]),
        "train": (dreach.train, {"spec": spec, "out_dir": None},
                  ["spec", "out_dir", "make_datasets", "show_progress", "targets", "resume"]),
        "evaluate": (dreach.evaluate, {"spec": spec, "weights": weights},
                     ["spec", "weights", "out_dir", "learning", "targets", "overwrite"]),
        "run": (dreach.run, {"spec": spec}, ["spec", "out_dir", "targets", "realtime"]),
        "robots": (dreach.robots, {}, []),
        "robot": (dreach.robot, {"name": "ur5"}, None),
        "solve_ik": (dreach.solve_ik, {"robot_model": "ur5", "target": ur5_pose},
                     ["robot_model", "target", "q_seed_deg", "pos_tol_m", "rot_tol_rad", "restarts",
                      "max_iters", "rng", "timeout_ms", "method", "placo_steps", "rot_weight",
                      "base", "tool"]),
        "solve_position": (dreach.solve_position, {"robot": "ur5", "pos_m": ur5_pose[:3, 3]},
                           ["robot", "pos_m", "base", "tool", "q_seed_deg", "pos_tol_m", "restarts",
                            "rng"]),
        "fk_world": (dreach.fk_world, {"robot": "ur5", "q_deg": q6}, None),
        "load_weights": (dreach.load_weights, {"path": weights_file}, None),
        "Weights": (dreach.Weights, {"state": weights}, ["state", "source"]),
        "SNNPolicy": (dreach.SNNPolicy, {"network": spec.network, "n_joints": 1},
                      ["network", "n_joints", "seed", "weights", "batch"]),
        "SNNPolicy.from_weights": (dreach.SNNPolicy.from_weights, {"path": weights},
                                   ["path", "run", "seed", "batch"]),
        "SNNPolicy.from_spec": (dreach.SNNPolicy.from_spec, {"spec": spec}, ["spec", "seed", "batch"]),
        "SNNPolicy.__call__": (policy, {"angle_deg": [0.0], "target_deg": [10.0]},
                               ["angle_deg", "target_deg", "reward_up", "reward_down"]),
        "TargetSet": (dreach.TargetSet, {"ids": [0], "q_deg": [q6], "pos_m": [[0.1, 0.2, 0.3]],
                                         "quat_xyzw": [[0, 0, 0, 1.0]]},
                      ["ids", "q_deg", "pos_m", "quat_xyzw"]),
        "TargetSet.from_joints": (dreach.TargetSet.from_joints, {"robot": "ur5", "q_deg": [[10.0]]},
                                  None),
        "TargetSet.from_positions": (dreach.TargetSet.from_positions,
                                     {"robot": "ur5", "pos_m": [ur5_pose[:3, 3]]}, None),
        "ReachLoop.from_spec": (dreach.ReachLoop.from_spec, {"spec": spec},
                                ["spec", "weights", "split", "controller", "targets"]),
        "closed_loop": (dreach.closed_loop, {"loop": loop, "stop": True}, ["loop", "on_step"]),
        "ReachEnv": (dreach.ReachEnv, {"spec": spec, "targets": targets},
                     ["spec", "robot", "dof", "split", "reward", "render_mode", "targets"]),
        "ReachVectorEnv": (dreach.ReachVectorEnv, {"num_envs": 2, "spec": spec},
                           ["num_envs", "spec", "robot", "dof", "split", "reward", "targets"]),
    }


def _closed(value) -> None:
    for obj in value if isinstance(value, tuple) else (value,):
        close = getattr(obj, "close", None)
        if callable(close) and not isinstance(obj, np.ndarray):
            close()


def test_every_public_name_is_covered(spec, weights, ur5_pose, weights_file):
    cases = _cases(spec, weights, ur5_pose, weights_file)
    errors = {n for n in dreach.__all__ if isinstance(getattr(dreach, n), type)
              and issubclass(getattr(dreach, n), Exception)}
    covered = {name.split(".")[0] for name in cases}
    assert set(dreach.__all__) - errors - NOT_CALLED <= covered


def _bad_values(name: str, param: str) -> list:
    if param == "spec" and name in ("train", "evaluate", "run"):
        return [b for b in BAD if not (isinstance(b, dict) and not b)]  # {}: the defaults, valid
    return BAD


def _shown(value) -> str:
    return repr(value)[:30] if not isinstance(value, np.ndarray) else f"ndarray{value.shape}"


def test_bad_input_is_a_one_line_dreach_error(spec, weights, ur5_pose, weights_file, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a value taken as an output dir lands here
    failures = []
    for name, (fn, good, spoil) in _cases(spec, weights, ur5_pose, weights_file).items():
        _closed(fn(**good))  # the good call works
        params = list(good) if spoil is None else spoil
        for param in params:
            for bad in _bad_values(name, param):
                try:
                    _closed(fn(**{**good, param: bad}))
                except dreach.DreachError as exc:
                    if "\n" in str(exc) or not str(exc):
                        failures.append(f"{name}({param}={_shown(bad)}): not one line: {exc!r}")
                except Exception as exc:  # noqa: BLE001 - what the test is looking for
                    first = str(exc).splitlines()[0] if str(exc) else ""
                    failures.append(f"{name}({param}={_shown(bad)}): {type(exc).__name__}: {first}")
    assert not failures, f"{len(failures)} calls:\n" + "\n".join(failures[:40])


def test_the_cases_spoil_real_parameters(spec, weights, ur5_pose, weights_file):
    for name, (fn, good, spoil) in _cases(spec, weights, ur5_pose, weights_file).items():
        if name == "ExperimentSpec":
            continue  # fields, not parameters
        params = inspect.signature(fn).parameters
        names = set(params)
        if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
            names |= set(dreach.api.OPTIONS)  # the commands' keyword options
        assert set(good) | set(spoil or ()) <= names, name
