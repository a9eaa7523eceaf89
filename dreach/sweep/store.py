"""The per-task result store of a sweep: what ``--resume`` continues from.

One file per (cell, seed) under ``.tasks/`` of the output dir, written atomically as the driver
receives a task's result: the rows, the worker and wall time, and the key it is valid for (the
spec's sha256, the datasets' sha256 and the dreach code version). A file whose key differs (another
spec, another dataset, an older dreach) or that cannot be read counts as missing, so its task runs
again; a grain change (``seeds_per_task``) keeps every finished seed.
"""

from __future__ import annotations

from ..exceptions import OutputError
from ..files.io import read_json, read_npz, write_json_atomic, write_npz_atomic
from ..files.outdir import OutputDir

STORE_DIR = ".tasks"
MAX_TASK_BYTES = 256_000_000


def unit_name(kind: str, dof: int, k: int | None, seed: int) -> str:
    """The store file of one seed of one cell (without suffix)."""
    cell = f"dof{dof}_k{k}" if kind == "snn" else f"ik_dof{dof}"
    return f"{STORE_DIR}/{cell}_seed{seed}"


class TaskStore:
    """Finished (cell, seed) results of one sweep's output dir."""

    def __init__(self, owned: OutputDir, key: dict) -> None:
        self.owned, self.key = owned, dict(key)

    def load(self, kind: str, dof: int, k: int | None, seed: int, need_state: bool) -> dict | None:
        """The stored result, or None if absent, damaged or written under another key."""
        name = unit_name(kind, dof, k, seed)
        path = self.owned.root / f"{name}.json"
        if not path.exists() or {f"{name}.json", f"{name}.npz"} & self.owned.untrusted:
            return None  # absent, or not the bytes dreach wrote (a resume found it changed)
        try:  # a regular file, bounded, nested as dreach writes it; else not a result
            data = read_json(path, "sweep task", MAX_TASK_BYTES, OutputError, note=False)
        except OutputError:
            return None
        if not isinstance(data, dict) or data.get("key") != self.key or not isinstance(data.get("rows"), dict):
            return None
        if need_state and kind == "snn":
            try:
                data["state"] = read_npz(self.owned.root / f"{name}.npz", "task state")
            except Exception:  # noqa: BLE001 - an unreadable state is a missing result
                return None
        return data

    def save(self, kind: str, dof: int, k: int | None, seed: int, rows: dict[str, str],
             info: dict, state: dict | None) -> None:
        """Write one seed's result (its state first: the JSON is what makes it count)."""
        name = unit_name(kind, dof, k, seed)
        # replace: a damaged store file counts as missing and is written again (it is dreach's)
        if state is not None:
            write_npz_atomic(self.owned.path(f"{name}.npz", replace=True), state)
        write_json_atomic(self.owned.path(f"{name}.json", replace=True),
                          {"key": self.key, "rows": rows, **info})
