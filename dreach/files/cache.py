"""The per-user cache folder and the default datasets of a robot (one rule for specs and envs).

A spec without ``dataset:`` (or without one of its splits), and an env built without a spec,
take the robot's default datasets: the committed ``data/{robot}_{split}.csv`` of this source
tree when it has them (ur5, panda, so100), else ``{cache}/datasets/{robot}_{split}.csv``,
generated on first use (``--make-datasets``; envs generate them). Nothing goes into the working
directory. The cache folder is platformdirs' user cache dir for ``dreach`` when platformdirs is
installed, else ``$XDG_CACHE_HOME/dreach``, else ``~/.cache/dreach``.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

COMMITTED_DATA = Path(__file__).resolve().parents[2] / "data"
SPLIT_SEEDS = {"train": 1, "test": 2}
SPLIT_N = 100


def cache_dir() -> Path:
    """The per-user cache folder (not created here: the writers make the folders they fill)."""
    try:
        import platformdirs  # optional: the platform's own place (macOS, Windows)
    except ImportError:
        xdg = os.environ.get("XDG_CACHE_HOME")
        base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
        return base / "dreach"
    return Path(platformdirs.user_cache_dir("dreach"))


def robot_key(robot: dict) -> str:
    """A name for a robot section's datasets: ``ur5``, a built-in's name, ``chainN``, or a user
    URDF's file stem with a hash of its path, tool link and joints."""
    kind = robot.get("kind", "ur5")
    if kind == "chain":
        return f"chain{robot.get('dof', robot.get('controlled_joints'))}"
    if kind == "urdf" and robot.get("name"):
        return str(robot["name"])
    if kind == "urdf":
        ident = json.dumps([str(robot.get("path")), robot.get("tool_link"), robot.get("joints")])
        return f"{Path(str(robot.get('path'))).stem}-{hashlib.sha256(ident.encode()).hexdigest()[:10]}"
    return "ur5"


def default_dataset_path(key: str, split: str, generation: dict | None = None) -> str:
    """Where a split of robot ``key``'s default dataset lives (see the module docstring).
    ``generation``: the dataset section's sampling fields when they are not the defaults; the
    file is then a cached one of its own (keyed by a hash of them), never the committed one."""
    name = f"{key}_{split}.csv"
    if generation is None and (COMMITTED_DATA / name).exists():
        return str(COMMITTED_DATA / name)
    if generation is not None:
        digest = hashlib.sha256(json.dumps(generation, sort_keys=True).encode()).hexdigest()[:10]
        name = f"{key}-{digest}_{split}.csv"
    return str(cache_dir() / "datasets" / name)
