"""No input file can run code when dreach reads it: each kind of input (spec, dataset CSV, its
JSON sidecar, weights, agent, URDF, manifest, journal) is given a payload that would run if the
file were unpickled or loaded by an unsafe YAML loader, and the payload must not run (a marker
directory it would create stays absent) while dreach refuses the file in one line or reads it as
plain data. The payloads are shown to be live: unpickling one does create the marker."""

from __future__ import annotations

import base64
import io
import json
import os
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest
from tiny import dreach, tiny_spec, write_spec

import dreach as dr
from dreach.exceptions import DreachError, WeightsError

try:
    import cloudpickle
    import stable_baselines3  # noqa: F401
    import torch

    HAVE_SB3 = True
except ImportError:
    HAVE_SB3 = False
needs_sb3 = pytest.mark.skipif(not HAVE_SB3, reason="the rl extra is not installed")


class Payload:
    """Unpickling this creates the directory ``marker`` (a harmless stand-in for any command)."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (os.makedirs, (self.marker, 0o777, True))


def payload_pickle(marker: Path) -> bytes:
    return pickle.dumps(Payload(marker))


def test_the_payload_is_live(tmp_path):
    """The stand-in does run when unpickled: an absent marker below means dreach did not."""
    marker = tmp_path / "ran"
    pickle.loads(payload_pickle(marker))
    assert marker.is_dir()


def one_line(exc: BaseException) -> str:
    text = str(exc)
    assert "\n" not in text and text, text
    return text


# ------------------------------------------------------------------------------ agents
def sac_spec() -> dict:
    return tiny_spec(seeds=[0], controller={"kind": "sac", "budget_steps": 120, "n_envs": 2,
                                            "hyper": {"learning_starts": 40, "batch_size": 16,
                                                      "net_arch": [8]}})


@pytest.fixture(scope="module")
def trained():
    if not HAVE_SB3:
        pytest.skip("the rl extra is not installed")
    spec = dr.load_spec(sac_spec())
    return spec, dr.train(spec).agent


def sb3_zip_with_payloads(model, marker: Path) -> tuple[bytes, list[str]]:
    """stable-baselines3's own save of ``model`` with every ``:serialized:`` entry of its ``data``
    (what SB3's load cloudpickle-loads) and every .pth member replaced by the payload."""
    buf = io.BytesIO()
    model.save(buf)
    src = zipfile.ZipFile(io.BytesIO(buf.getvalue()))
    data = json.loads(src.read("data"))
    evil = base64.b64encode(cloudpickle.dumps(Payload(marker))).decode()
    planted = []
    for key, value in data.items():
        if isinstance(value, dict) and ":serialized:" in value:
            value[":serialized:"] = evil
            planted.append(f"data:{key}")
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as zf:
        for name in src.namelist():
            if name == "data":
                zf.writestr(name, json.dumps(data))
            elif name.endswith(".pth"):
                zf.writestr(name, payload_pickle(marker))
                planted.append(name)
            else:
                zf.writestr(name, src.read(name))
    return out.getvalue(), planted


@needs_sb3
def test_a_stable_baselines3_save_with_payloads_everywhere_is_refused_and_nothing_runs(trained, tmp_path):
    spec, model = trained
    marker = tmp_path / "ran"
    raw, planted = sb3_zip_with_payloads(model, marker)
    assert len(planted) >= 4 and "data:observation_space" in planted and "policy.pth" in planted
    path = tmp_path / "evil_agent.zip"
    path.write_bytes(raw)
    from dreach.agents.agent_file import load_agent

    with pytest.raises(WeightsError) as err:
        load_agent(spec, path)
    text = one_line(err.value)
    assert text.startswith(f"{path}: not a dreach sac agent (holds 'data'") and "only agent.json and policy.pth" \
        in text
    with pytest.raises(WeightsError):
        dr.evaluate(spec, path)
    assert not marker.exists()
    # the payloads are live: SB3's own reader of `data` runs them
    from stable_baselines3.common.save_util import json_to_data

    json_to_data(zipfile.ZipFile(path).read("data").decode(), custom_objects=None)
    assert marker.is_dir()


@needs_sb3
@pytest.mark.slow
def test_the_cli_refuses_an_evil_agent_zip_in_one_line_before_anything_runs(trained, tmp_path):
    spec, model = trained
    marker = tmp_path / "ran"
    path = tmp_path / "evil_agent.zip"
    path.write_bytes(sb3_zip_with_payloads(model, marker)[0])
    spec_path = write_spec(tmp_path / "s.yaml", sac_spec())
    res = dreach("evaluate", str(spec_path), "--weights", str(path), "--out", str(tmp_path / "ev"),
                 "--no-progress")
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "not a dreach sac agent (holds 'data'" in res.stderr and "Traceback" not in res.stderr
    assert not marker.exists()


def dreach_agent_zip(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


@needs_sb3
def test_a_dreach_agent_file_is_read_as_tensors_only(trained, tmp_path):
    spec, model = trained
    from dreach.agents.agent_file import agent_bytes, load_agent

    good = agent_bytes(model, spec)
    assert agent_bytes(model, spec) == good  # same parameters, same bytes
    members = {n: zipfile.ZipFile(io.BytesIO(good)).read(n) for n in ("agent.json", "policy.pth")}
    again = load_agent(spec, good)
    for key, value in model.policy.state_dict().items():
        assert torch.equal(value, again.policy.state_dict()[key]), key
    marker = tmp_path / "ran"

    # a payload as policy.pth: a full pickle (torch.save of any object is one)
    evil = io.BytesIO()
    torch.save({"actor.latent_pi.0.weight": Payload(marker)}, evil)
    for pth in (evil.getvalue(), payload_pickle(marker)):
        with pytest.raises(WeightsError, match=r"^agent: policy.pth: not a dict of tensors \(") as err:
            load_agent(spec, dreach_agent_zip({**members, "policy.pth": pth}))
        one_line(err.value)
    # any other member (a payload or not) is refused before anything is read
    with pytest.raises(WeightsError, match=r"^agent: not a dreach sac agent \(holds 'data';"):
        load_agent(spec, dreach_agent_zip({**members, "data": payload_pickle(marker)}))
    with pytest.raises(WeightsError, match=r"^agent: not a dreach sac agent \(holds 'agent.json'; "):
        load_agent(spec, dreach_agent_zip({"agent.json": members["agent.json"]}))
    assert not marker.exists()

    # settings that do not fit the spec, parameters that do not fit the policy, NaN parameters
    settings = json.loads(members["agent.json"])
    for key, value, field in (("kind", "td3", "controller.kind"), ("dof", 2, "robot.dof"),
                              ("net_arch", [9], "controller.hyper.net_arch")):
        bad = json.dumps({**settings, key: value}).encode()
        with pytest.raises(WeightsError, match=rf"^agent: an agent with {key} .*; the spec's {field} is "):
            load_agent(spec, dreach_agent_zip({**members, "agent.json": bad}))
    state = torch.load(io.BytesIO(members["policy.pth"]), weights_only=True)
    for change, pattern in ((lambda s: s.pop(next(iter(s))), r"do not fit the spec's sac policy"),
                            (lambda s: s[next(iter(s))].fill_(float("nan")), r"holds NaN or inf")):
        s = {k: v.clone() for k, v in state.items()}
        change(s)
        pth = io.BytesIO()
        torch.save(s, pth)
        with pytest.raises(WeightsError, match=pattern) as err:
            load_agent(spec, dreach_agent_zip({**members, "policy.pth": pth.getvalue()}))
        one_line(err.value)
    with pytest.raises(WeightsError, match=r"^agent: not a dreach sac agent \(not a zip file\)"):
        load_agent(spec, b"PK\x03\x04 not really")


@needs_sb3
def test_an_agent_member_that_inflates_past_its_bound_is_refused_before_inflating(trained, monkeypatch):
    spec, model = trained
    from dreach.agents import agent_file as rl

    good = rl.agent_bytes(model, spec)
    members = {n: zipfile.ZipFile(io.BytesIO(good)).read(n) for n in ("agent.json", "policy.pth")}
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("agent.json", members["agent.json"])
        zf.writestr("policy.pth", b"\0" * (8 << 20))  # 8 MiB of zeros: ~8 KB deflated
    monkeypatch.setattr(rl, "MAX_AGENT_BYTES", 1 << 20)
    assert len(buf.getvalue()) < 64 << 10
    with pytest.raises(WeightsError, match=r"^agent: policy.pth: inflates to more than 1048576 bytes"):
        rl.load_agent(spec, buf.getvalue())


# ------------------------------------------------------------------------ the other inputs
def test_a_spec_with_python_yaml_tags_is_refused_and_nothing_runs(tmp_path):
    marker = tmp_path / "ran"
    for tag in ("!!python/object/apply:os.mkdir", "!!python/object/new:os.mkdir"):
        path = tmp_path / "s.yaml"
        path.write_text(f"name: x\nrobot: {tag} [{json.dumps(str(marker))}]\n")
        with pytest.raises(DreachError, match=rf"^{path}: ") as err:
            dr.load_spec(path)
        one_line(err.value)
    path.write_bytes(payload_pickle(marker))
    with pytest.raises(DreachError) as err:
        dr.load_spec(path)
    one_line(err.value)
    assert not marker.exists()


def test_a_pickled_weights_file_or_checkpoint_is_refused_and_nothing_runs(tmp_path):
    from dreach.files.io import read_npz
    from dreach.loop.policy import load_weights

    marker = tmp_path / "ran"
    path = tmp_path / "weights.npz"
    np.savez(path, w=np.array([Payload(marker)], dtype=object))  # an object array: a pickle
    for read in (load_weights, lambda p: read_npz(p, "resume checkpoint"),
                 lambda p: dr.SNNPolicy.from_weights(p)):
        with pytest.raises(WeightsError, match=rf"^{path}: not a readable .npz") as err:
            read(path)
        one_line(err.value)
    path.write_bytes(payload_pickle(marker))  # a bare pickle named .npz
    with pytest.raises(WeightsError) as err:
        load_weights(path)
    one_line(err.value)
    assert not marker.exists()


def test_a_dataset_csv_or_sidecar_holding_a_payload_is_refused_and_nothing_runs(tmp_path):
    from dreach.arms.ik.datafile import load_dataset, sidecar_path

    marker = tmp_path / "ran"
    csv = tmp_path / "d.csv"
    for csv_bytes, side_bytes in ((payload_pickle(marker), b"{}"),
                                  (b"target_id,q0_deg\n0,1\n", payload_pickle(marker)),
                                  (b"target_id,q0_deg\n0,1\n",
                                   f"!!python/object/apply:os.mkdir [{json.dumps(str(marker))}]".encode())):
        csv.write_bytes(csv_bytes)
        sidecar_path(csv).write_bytes(side_bytes)
        with pytest.raises(DreachError) as err:
            load_dataset(csv, 1)
        one_line(err.value)
    assert not marker.exists()


def test_a_urdf_with_entities_or_a_payload_is_refused_and_nothing_runs(tmp_path):
    from dreach.urdf.read import load_urdf_robot

    marker = tmp_path / "ran"
    secret = tmp_path / "secret.txt"
    secret.write_text("not for dreach")
    path = tmp_path / "r.urdf"
    for text in (payload_pickle(marker),
                 f'<?xml version="1.0"?><!DOCTYPE r [<!ENTITY s SYSTEM "file://{secret}">]>'
                 '<robot name="&s;"><link name="a"/></robot>'.encode(),
                 b'<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;'
                 b'&a;&a;&a;&a;&a;"><!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;">]><robot name="&c;">'
                 b'<link name="a"/></robot>'):
        path.write_bytes(text)
        with pytest.raises(DreachError) as err:
            load_urdf_robot(path, "a")
        assert "not for dreach" not in one_line(err.value)
    assert not marker.exists()


def test_a_manifest_holding_a_payload_is_refused_and_nothing_runs(tmp_path):
    from dreach.files.outdir import OutputDir

    marker = tmp_path / "ran"
    out = tmp_path / "out"
    out.mkdir()
    for raw in (payload_pickle(marker),
                json.dumps({"format": "dreach-output-dir", "files": [], "x": {
                    ":serialized:": base64.b64encode(payload_pickle(marker)).decode()}}).encode()):
        (out / "manifest.json").write_bytes(raw)
        try:
            OutputDir.claim(out, "train", "0" * 64, resume=True).release()
        except DreachError as exc:
            one_line(exc)
    assert not marker.exists()
