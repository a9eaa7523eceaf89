"""The resume state of a run in its output dir: the journals of finished rows under ``.resume/``
and the checkpoint that continues from exactly there.

Rows are appended to per-stage, per-run journal files and a checkpoint (``.resume/state.npz``:
every engine's state, the loop state, the journal sizes) is written atomically at target
boundaries, at every stage end and when a signal stops the loop. ``--resume`` truncates the
journals to the checkpoint's sizes and continues from it; as every random number is keyed by
(seed, joint, cycle), the outputs are the bytes of an uninterrupted run.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pandas as pd

from ..arms.ik.targets import TargetSet
from ..exceptions import OutputError
from ..files.io import atomic_open, read_npz, write_npz_atomic
from ..files.outdir import OutputDir
from ..loop import LoopState
from ..loop.results import (
    STEPS_CSV_COLUMNS,
    TARGET_COLUMNS,
    StepLog,
    csv_header,
    csv_rows,
    pose_columns,
    target_pose_rows,
)

RESUME_DIR = ".resume"
CHECKPOINT = f"{RESUME_DIR}/state.npz"


class Journal:
    """Rows of finished targets, steps and visited target poses, appended per stage and run to
    files under .resume/.

    ``stage_targets`` holds each stage's TargetSet (where the poses of its visited targets are read).
    """

    KINDS = ("targets", "steps", "poses")

    def __init__(self, out: OutputDir, seeds: list[int], steps: bool,
                 stage_targets: list[TargetSet] | None = None,
                 target_columns: list[str] | None = None) -> None:
        self.out, self.seeds, self.steps = out, sorted(seeds), steps
        self.stage_targets = stage_targets or []
        self.target_columns = list(target_columns or TARGET_COLUMNS)

    def name(self, stage: int, seed: int, kind: str) -> str:
        """Journal file of one stage, run and kind (targets, steps or poses)."""
        return f"{RESUME_DIR}/{stage}.{seed}.{kind}.csv"

    def names(self) -> list[str]:
        """Every journal file the manifest lists."""
        return [n for n in self.out.manifest["files"] if n.startswith(f"{RESUME_DIR}/")
                and n.endswith(tuple(f".{k}.csv" for k in self.KINDS))]

    def append(self, stage: int, recorder: StepLog) -> None:
        """Move the recorder's rows to the journals (flushed to disk)."""
        targets, steps = recorder.take()
        tables = [("targets", targets), ("steps", steps)]
        if stage < len(self.stage_targets):  # the poses of the targets these steps visited
            tables.append(("poses", steps))
        for kind, frame in tables:
            if frame.empty:
                continue
            for seed, rows in frame.groupby("seed", sort=True):
                text = csv_rows(target_pose_rows(rows, self.stage_targets[stage]) if kind == "poses"
                                else rows)
                self.out.append(self.name(stage, int(seed), kind), text.encode("utf-8"))

    def sizes(self) -> dict[str, int]:
        """Byte size of every journal file (what a checkpoint records)."""
        return {n: (self.out.root / n).stat().st_size for n in self.names()
                if (self.out.root / n).exists()}

    def truncate(self, sizes: dict[str, int]) -> None:
        """Cut every journal back to ``sizes`` (files not in it are emptied); OutputError if one is
        shorter than ``sizes`` says (rows the checkpoint counts on are gone)."""
        for name in self.names():
            path = self.out.root / name
            have = path.stat().st_size if path.exists() else 0
            if have < int(sizes.get(name, 0)):
                raise OutputError(f"{path}: {have} bytes, shorter than the {int(sizes[name])} its "
                                  f"checkpoint counts on; --resume refused: pass --overwrite to "
                                  "start over")
        for name in self.names():
            self.out.truncate(name, int(sizes.get(name, 0)))

    def write_table(self, path: Path, kind: str, n_stages: int) -> None:
        """The stages' journals of ``kind`` as one CSV (stages in order, runs by seed)."""
        with atomic_open(path, "w") as out:
            out.write(csv_header(self.target_columns if kind == "targets" else STEPS_CSV_COLUMNS))
            for stage in range(n_stages):
                for seed in self.seeds:
                    name = self.name(stage, seed, kind)
                    if (self.out.root / name).exists():
                        out.write(self.out.read_own(name).decode("utf-8"))

    def write_poses(self, path: Path, n_stages: int, n_joints: int) -> None:
        """``target_poses.csv``: one row per (phase, target) visited, in order of first visit
        (stages in order, runs by seed), the journals' text kept as written (same bytes on resume,
        however the rows were split between checkpoints)."""
        columns = pose_columns(n_joints)
        frames = []
        for stage in range(n_stages):
            for seed in self.seeds:
                name = self.name(stage, seed, "poses")
                if (self.out.root / name).exists() and (self.out.root / name).stat().st_size:
                    frames.append(pd.read_csv(io.BytesIO(self.out.read_own(name)), header=None,
                                              names=columns, dtype=str, keep_default_na=False))
        table = (pd.concat(frames, ignore_index=True).drop_duplicates(["phase", "target_id"])
                 if frames else pd.DataFrame(columns=columns))
        with atomic_open(path, "w") as out:
            out.write(csv_header(columns))
            out.write(csv_rows(table))



def drop_journal(out: OutputDir) -> None:
    """Remove the journals and checkpoint of a complete run (and their manifest entries)."""
    out.discard_all([n for n in out.manifest["files"] if n.startswith(f"{RESUME_DIR}/")])
    if (out.root / RESUME_DIR).is_dir() and not any((out.root / RESUME_DIR).iterdir()):
        (out.root / RESUME_DIR).rmdir()


def checkpoint(out: OutputDir, journal: Journal, networks, sha: str, stage: int,
                state: LoopState | None, recorder: StepLog | None = None) -> None:
    """Journal the recorder's rows, then write the state that continues from exactly there."""
    if recorder is not None:
        journal.append(stage, recorder)
    meta = {"spec_sha256": sha, "stage": stage, "in_stage": state is not None,
            "journal": journal.sizes()}
    arrays = {f"net/{k}": v for k, v in networks.state_dict().items()}
    if state is not None:
        arrays.update(state.state_dict())
    arrays["meta"] = np.array(json.dumps(meta, sort_keys=True))
    write_npz_atomic(out.path(CHECKPOINT), arrays)


def restore(out: OutputDir, journal: Journal, networks, sha: str) -> tuple[int, dict | None]:
    """(first stage, its loop state) from the checkpoint of a resumed dir; journals cut to it."""
    path = out.root / CHECKPOINT
    if not out.resumed or not path.exists():
        journal.truncate({})
        return 0, None
    d = read_npz(path, "resume checkpoint")
    try:
        meta = json.loads(str(d["meta"]))
        stage, in_stage, sizes = int(meta["stage"]), bool(meta["in_stage"]), dict(meta["journal"])
    except (KeyError, ValueError, TypeError):
        raise OutputError(f"{path}: damaged resume checkpoint; pass --overwrite to start over") from None
    if meta.get("spec_sha256") != sha:
        raise OutputError(f"{path}: written for another spec (sha256 differs); pass --overwrite")
    networks.load_state_dict({k[4:]: v for k, v in d.items() if k.startswith("net/")})
    journal.truncate(sizes)
    return stage, ({k: v for k, v in d.items() if not k.startswith(("net/", "meta"))}
                   if in_stage else None)
