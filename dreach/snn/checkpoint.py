"""The engine's checkpoint: its format versions, the state arrays it holds, and the checks that a
checkpoint fits a network (shape, format, the spec fields the state depends on, finite weights
within their bounds)."""

from __future__ import annotations

import json

import numpy as np

from ..exceptions import WeightsError
from ..files.io import MAX_JSON_DEPTH, json_depth
from ..spec import NETWORK_PRESETS, NetworkSpec

# Checkpoint formats: 2 (the state arrays per network, whatever the blocking in memory), 3 (2
# without the all-zero array "hl", which is then ignored); 1 (the engine before blocks, other
# arrays) never loaded into this engine and is refused by its number.
CHECKPOINT_VERSION = 3
READABLE_VERSIONS = (2, 3)
# Per-network state arrays (checkpoints hold them in this layout whatever the blocking);
# "st" (G, 4, n_iaf) and "ring" (G, d, 2, n_iaf) are the iaf state, kept in blocks in memory.
STATE_ARRAYS = (
    "st", "ring", "sv", "sring", "scount", "kplus", "kminus",
    "w", "ct", "pring", "pcount", "dring", "n_vt", "sign_latched",
)
NETWORK_ARRAYS = STATE_ARRAYS[2:]
# The fine subtract block's state (``subtract.fine_range_deg``), saved as "fine/<name>".
FINE_ARRAYS = ("fine_sv", "fine_sring", "fine_scount", "fine_mag", "fine_sign", "coarse_sign",
               "delta_deg")
# Fields of the closed loop's learning rules, not of the network: weights trained under one
# setting are the same network's weights under another.
LOOP_RULE_FIELDS = ("backend", "preset", "reward_scale_deg", "rest_after_hold_steps")


def spec_fingerprint(net: NetworkSpec) -> str:
    """The spec fields the engine's state depends on (all but LOOP_RULE_FIELDS), as JSON."""
    d = net.model_dump(mode="json")
    for key in LOOP_RULE_FIELDS:
        d.pop(key, None)
    if d.get("graded_state") is None:  # (the fingerprint of checkpoints written before it)
        d.pop("graded_state", None)
    return json.dumps(d, sort_keys=True)


def stored_spec(net: NetworkSpec) -> str:
    """The network spec a checkpoint stores: the fingerprint's fields and the preset that ran
    (left out of every comparison: it names defaults, the fields say what they were)."""
    return json.dumps({**json.loads(spec_fingerprint(net)), "preset": net.preset}, sort_keys=True)


def stored_preset(fields: dict) -> str:
    """The preset of a stored network spec: the one it names, else (checkpoints written before it
    was stored) the preset whose fields differ from the stored ones in the fewest places."""
    if fields.get("preset") in NETWORK_PRESETS:
        return str(fields["preset"])
    mine = {k: v for k, v in fields.items() if k not in LOOP_RULE_FIELDS}

    def misses(preset: str) -> int:
        theirs = json.loads(spec_fingerprint(NetworkSpec(preset=preset)))
        return sum(mine.get(k) != theirs.get(k) for k in set(mine) | set(theirs))

    return min(NETWORK_PRESETS, key=misses)


def _network_fields(fingerprint: str) -> dict | None:
    """A stored fingerprint's fields without LOOP_RULE_FIELDS (checkpoints written before they
    were left out still hold some of them); None if it is no JSON object."""
    if json_depth(fingerprint) > MAX_JSON_DEPTH:
        return None  # not a fingerprint dreach wrote (and json.loads would recurse too deep)
    try:
        d = json.loads(fingerprint)
    except (ValueError, RecursionError):
        return None
    if not isinstance(d, dict):
        return None
    return {k: v for k, v in d.items()
            if k not in LOOP_RULE_FIELDS and not (k == "graded_state" and v is None)}


def check_checkpoint(d, arrays, n_batch: int, n_joints: int, net: NetworkSpec) -> None:
    """WeightsError unless checkpoint ``d`` has ``arrays``, a format version this engine reads
    (if it has one) and fits this shape and spec."""
    checkpoint_version(d, required=False)
    missing = [k for k in (*arrays, "shape", "spec") if k not in d]
    if missing:
        raise WeightsError(f"checkpoint: missing arrays {missing}")
    shape = tuple(int(x) for x in np.asarray(d["shape"]))
    if shape != (n_batch, n_joints):
        raise WeightsError(f"checkpoint: shape (n_batch, n_joints) {shape} does not match "
                           f"{(n_batch, n_joints)}")
    if _network_fields(str(np.asarray(d["spec"]))) != json.loads(spec_fingerprint(net)):
        raise WeightsError("checkpoint: its network spec differs from this network's spec")
    check_weight_values(d, net)


def check_weight_values(d, net: NetworkSpec) -> None:
    """WeightsError unless every float array of checkpoint ``d`` is finite and its weights ``w``
    lie in the spec's [w_min, w_max]: the one check of weights wherever they come in (a file, a
    result's arrays in memory, a policy's)."""
    for key, value in d.items():
        arr = np.asarray(value)
        if arr.dtype.kind in "fc" and not np.all(np.isfinite(arr)):
            raise WeightsError(f"checkpoint: array {key} holds NaN or inf; allowed: finite values")
    w = np.asarray(d.get("w", np.zeros(0)))
    syn = net.synapse
    if w.dtype.kind != "f" or (w.size and (w.min() < syn.w_min or w.max() > syn.w_max)):
        raise WeightsError(f"checkpoint: array w must be float weights in [w_min, w_max] = "
                           f"[{syn.w_min}, {syn.w_max}]")


def checkpoint_version(d, required: bool = True) -> int | None:
    """The format version of checkpoint ``d`` (None if it has none and ``required`` is False, as
    a NEST backend's weights); WeightsError unless it is one of READABLE_VERSIONS (version 2 also
    holds an all-zero array ``hl``, which is not read)."""
    if "version" not in d:
        if not required:
            return None
        raise WeightsError("checkpoint: no format version (not written by JointNetworks.save)")
    try:
        v = int(np.asarray(d["version"]))
    except (TypeError, ValueError):
        raise WeightsError(f"checkpoint: format version {np.asarray(d['version'])!r} is not an "
                           "integer") from None
    if v not in READABLE_VERSIONS:
        raise WeightsError(f"checkpoint: format version {v} is not one this engine reads "
                           f"{READABLE_VERSIONS}")
    return v


