"""An agent's hyper-parameters are bounded by the memory they imply: the replay or rollout buffer
(as stable-baselines3 allocates it, measured) and the network's depth, refused in one line with the
figure before anything is allocated."""

from __future__ import annotations

import tracemalloc

import pytest
from tiny import tiny_spec

import dreach as dr
from dreach.agents.learn import MAX_BUFFER_BYTES, buffer_bytes, resolved_hyper
from dreach.exceptions import SpecError


def spec(kind="sac", dof=1, **hyper):
    return dr.load_spec(tiny_spec(seeds=[0], robot={"kind": "ur5", "dof": dof},
                                  controller={"kind": kind, "n_envs": 1, "hyper": hyper}))


def test_a_buffer_size_of_1e12_is_refused_with_the_figure_before_allocating():
    tracemalloc.start()
    try:
        # (the spec's source first, here an ExperimentSpec object, as for a file its path)
        with pytest.raises(SpecError, match=r"^ExperimentSpec: controller.hyper.buffer_size: 1000000000000 needs a "
                           r"44703.5 GiB "
                           r"replay buffer \(48 bytes a transition at 1 DoF\); allowed: at most 8 GiB, a "
                           r"buffer_size up to 178956970$"):
            dr.train(spec(buffer_size=10**12))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 64 << 20
    most = MAX_BUFFER_BYTES // 228
    resolved_hyper(spec(dof=6, buffer_size=most))
    with pytest.raises(SpecError, match=rf"a buffer_size up to {most}$"):
        resolved_hyper(spec(dof=6, buffer_size=most + 1))
    with pytest.raises(SpecError, match=r"^controller.hyper.n_steps: 1000000000 needs a .* rollout buffer"):
        resolved_hyper(spec("ppo", n_steps=10**9, batch_size=10**9))
    with pytest.raises(SpecError, match=r"^controller.hyper.net_arch: 17 layers; allowed: 1-16"):
        resolved_hyper(spec(net_arch=[4] * 17))
    with pytest.raises(SpecError, match=r"^controller.hyper.batch_size: 1000000000 is larger than buffer_size"):
        resolved_hyper(spec(batch_size=10**9))


@pytest.mark.parametrize(("kind", "hyper", "dof"), [("sac", {"buffer_size": 5000}, 1),
                                                    ("td3", {"buffer_size": 5000}, 6),
                                                    ("ppo", {"n_steps": 512, "batch_size": 64}, 6),
                                                    ("sac_her", {"buffer_size": 5000}, 6),
                                                    ("tqc_her_joint", {"buffer_size": 5000}, 3)])
def test_the_estimate_is_what_stable_baselines3_allocates(kind, hyper, dof):
    """Every array of the buffer (a HER buffer's observation dicts too) and, for HER, the empty
    info dict it keeps per transition."""
    pytest.importorskip("stable_baselines3")
    import sys

    import numpy as np

    from dreach.agents.agent_file import _spaces_env
    from dreach.agents.learn import make_model

    s = spec(kind, dof, **hyper)
    model = make_model(s, _spaces_env(s))
    buf = getattr(model, "replay_buffer", None) or model.rollout_buffer
    got = 0
    for v in vars(buf).values():
        if isinstance(v, dict):  # a Dict observation's parts
            got += sum(x.nbytes for x in v.values() if hasattr(x, "nbytes"))
        elif isinstance(v, np.ndarray) and v.dtype == object:  # HER's infos: pointers and dicts
            got += v.nbytes + sum(sys.getsizeof(x) for x in v.flat)
        elif hasattr(v, "nbytes"):
            got += v.nbytes
    _, resolved = resolved_hyper(s)
    assert buffer_bytes(kind, resolved, 1, dof) == got


def test_tqc_may_drop_no_quantile_but_must_keep_one():
    """top_quantiles_to_drop_per_net 0 is TQC without truncation (valid, once refused as < 1);
    dropping n_quantiles or more per net would leave no target quantile."""
    pytest.importorskip("sb3_contrib")
    from dreach.agents.agent_file import _spaces_env
    from dreach.agents.learn import make_model

    s = spec("tqc_her", 2, buffer_size=1000, top_quantiles_to_drop_per_net=0)
    assert resolved_hyper(s)[1]["top_quantiles_to_drop_per_net"] == 0
    assert make_model(s, _spaces_env(s)).top_quantiles_to_drop_per_net == 0
    with pytest.raises(SpecError, match=r"^controller.hyper.top_quantiles_to_drop_per_net: 25; allowed: 0-24 "
                       r"\(fewer than n_quantiles 25: TQC keeps at least one\)$"):
        resolved_hyper(spec("tqc_her", 2, top_quantiles_to_drop_per_net=25))
    with pytest.raises(SpecError, match=r"^controller.hyper.top_quantiles_to_drop_per_net: -1; allowed: an "
                       r"integer >= 0 \(default 2\)$"):
        resolved_hyper(spec("tqc_her", 2, top_quantiles_to_drop_per_net=-1))
    with pytest.raises(SpecError, match=r"^controller.hyper.n_quantiles: 0; allowed: an integer >= 1"):
        resolved_hyper(spec("tqc_her", 2, n_quantiles=0))
