"""experiments/adapt_small.yaml end to end: the committed cut-down adaptation experiment runs,
writes the perturbed rows and adaptation.csv, and its frozen network does not recover."""

import pandas as pd
import pytest
from tiny import ROOT, dreach

from dreach.loop.adaptation import ADAPTATION_COLUMNS
from dreach.loop.results import ADAPT_COLUMNS, TARGET_COLUMNS


@pytest.mark.slow
def test_adapt_small_runs_end_to_end(tmp_path):
    out = tmp_path / "adapt"
    proc = dreach("run", str(ROOT / "experiments" / "adapt_small.yaml"), "--out", str(out), "--no-progress",
                  timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    t = pd.read_csv(out / "targets.csv", keep_default_na=False)
    assert list(t.columns) == TARGET_COLUMNS + ADAPT_COLUMNS
    sizes = t.groupby(["controller", "phase"]).size().to_dict()
    for controller in ("snn", "snn_frozen", "ik"):
        assert (sizes[(controller, "learn")], sizes[(controller, "reverse")],
                sizes[(controller, "nominal")]) == (4, 6, 4)
    assert set(t[t.phase == "reverse"]["perturb_joints"].astype(str)) == {"1"}
    a = pd.read_csv(out / "adaptation.csv")
    assert list(a.columns) == ADAPTATION_COLUMNS
    assert len(a) == 3 * 3 * 3  # controllers x schedule phases x (arm + 2 joints)
    arm = a[a.joint == "all"].set_index(["controller", "phase"])
    # the reversed joint drives the arm away: neither the nominal IK model nor the frozen network
    # reaches a target of the reverse phase; 6 targets are fewer than the window, so no recovery
    for controller in ("ik", "snn_frozen"):
        assert arm.loc[(controller, "reverse"), "reached_first"] == 0.0
    assert arm["cycles_to_recover"].loc[(slice(None), "reverse")].isna().all()
    assert (arm.loc[(slice(None), "reverse"), "change"] == "reverse @1").all()


@pytest.mark.slow
def test_adapt_rl_small_runs_the_agents_beside_the_network(tmp_path):
    """experiments/adapt_rl_small.yaml: SAC + HER and PPO, frozen and online, through the same
    schedule and changes as the network, in targets.csv and adaptation.csv."""
    pytest.importorskip("stable_baselines3")  # the rl extra, which CI installs
    out = tmp_path / "adapt_rl"
    proc = dreach("run", str(ROOT / "experiments" / "adapt_rl_small.yaml"), "--out", str(out), "--no-progress",
                  timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    t = pd.read_csv(out / "targets.csv", keep_default_na=False)
    sizes = t.groupby(["controller", "phase"]).size().to_dict()
    agents = [f"{k}_{m}" for k in ("sac_her", "ppo") for m in ("frozen", "online")]
    for controller in ("snn", "snn_frozen", "ik", *agents):
        assert (sizes[(controller, "learn")], sizes[(controller, "reverse")],
                sizes[(controller, "nominal")]) == (4, 6, 4), controller
    assert set(t[(t.phase == "reverse")]["perturb_kind"]) == {"reverse"}
    a = pd.read_csv(out / "adaptation.csv")
    assert set(a.controller) == {"snn", "snn_frozen", "ik", *agents}
    assert len(a) == 7 * 3 * 3  # controllers x schedule phases x (arm + 2 joints)
