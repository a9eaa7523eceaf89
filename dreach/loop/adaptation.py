"""The metrics of adaptation (docs/adaptation.md): per controller, seed, phase and joint of a
perturbed schedule, the reached share and EE error before a change, in its first and its last
targets, and the cycles to recover by a moving window of targets."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

RECOVERY_WINDOW = 10  # targets in the moving window of the recovery rule
RECOVERY_SHARE = 0.95  # share of them that must be reached (10 of 10)
ADAPTATION_COLUMNS = [
    "controller", "seed", "phase", "joint", "change", "targets", "reached_before",
    "reached_first", "reached_end", "ee_mm_before", "ee_mm_first", "ee_mm_end",
    "dist_deg_before", "dist_deg_first", "dist_deg_end", "cycles_to_recover",
    "targets_to_recover",
]


def cycles_to_recover(reached: Sequence[bool], cycles: Sequence[float],
                      window: int = RECOVERY_WINDOW, share: float = RECOVERY_SHARE
                      ) -> tuple[float, float]:
    """(cycles, targets) from a change until the first moving window of ``window`` consecutive
    targets of which at least ``share`` are reached has ended (cycles summed over the targets up to
    that window's last); (NaN, NaN) if no window of the phase does (not recovered)."""
    hit = np.asarray(reached, dtype=float)
    spent = np.cumsum(np.asarray(cycles, dtype=float))
    need = share * window - 1e-9
    for end in range(window, len(hit) + 1):
        if hit[end - window:end].sum() >= need:
            return float(spent[end - 1]), float(end)
    return float("nan"), float("nan")


def _text(value) -> str:
    """A targets.csv field as written, whether read back as text or as a number (1.0 -> "1";
    blank -> "")."""
    if isinstance(value, float):
        return "" if value != value else f"{value:g}"
    return str(value)


def _change_label(rows) -> str:
    """The changes in force, e.g. ``gain 0.5 @3`` or ``noise 1 @0,1`` (``;`` between them)."""
    kind = _text(rows["perturb_kind"].iloc[0])
    if kind == "none":
        return "none"
    kinds, joints = kind.split(";"), _text(rows["perturb_joints"].iloc[0]).split(";")
    values = _text(rows["perturb_value"].iloc[0]).split(";")
    values += [""] * (len(kinds) - len(values))
    return ";".join(f"{k}{' ' + v if v else ''} @{j.replace(' ', ',')}"
                    for k, j, v in zip(kinds, joints, values, strict=False))


def adaptation(frame, phases: Sequence[str] | None = None, reach_deg: float = 5.0,
               window: int = RECOVERY_WINDOW, share: float = RECOVERY_SHARE):
    """The metrics of adaptation from a perturbed run's targets.csv rows (docs/adaptation.md).

    Per controller, seed and schedule phase (``phases`` in order; default: the phases of the rows
    but ``test``): the change the phase starts with (``scratch`` for the first phase, else its
    changes in force, ``none`` for the nominal arm), the reached share and mean EE position error
    [mm] of the ``window`` targets before the phase, of its first ``window`` and of its last
    ``window``, and the cycles (and targets) from its start to recovery
    (:func:`cycles_to_recover`; NaN: not recovered). ``joint`` is ``all`` for the arm (the reach
    rules), else a driven joint (0-based) scored by its own final distance < ``reach_deg``
    (``dist_deg_*``: its mean final distance). Rows: :data:`ADAPTATION_COLUMNS`.
    """
    import pandas as pd  # deferred: the loop imports this module for its trackers

    if phases is None:
        phases = [p for p in dict.fromkeys(frame["phase"]) if p != "test"]
    phases = list(phases)
    out = []
    for (controller, seed), run in frame.groupby(["controller", "seed"], sort=False):
        run = run[run["phase"].isin(phases)]
        run = run.iloc[np.argsort([phases.index(p) for p in run["phase"]], kind="stable")]
        joint_d = np.array([[float(x) for x in _text(s).split()] for s in run["joint_dist_deg"]])
        dof = joint_d.shape[1] if joint_d.ndim == 2 else 0
        pos = 0
        for k, phase in enumerate(phases):
            n = int((run["phase"] == phase).sum())
            if n == 0:
                continue
            here = run.iloc[pos:pos + n]
            change = "scratch" if k == 0 else _change_label(here)
            spans = {"before": slice(max(0, pos - window), pos), "first": slice(pos, pos + min(window, n)),
                     "end": slice(pos + max(0, n - window), pos + n)}
            scored = [("all", run["reached"].to_numpy().astype(bool), None)]
            scored += [(j, joint_d[:, j] < reach_deg, joint_d[:, j]) for j in range(dof)]
            for joint, hit, dist in scored:
                row = {"controller": controller, "seed": int(seed), "phase": phase,
                       "joint": str(joint), "change": change, "targets": n}
                for name, span in spans.items():
                    empty = span.stop <= span.start
                    row[f"reached_{name}"] = float("nan") if empty else float(np.mean(hit[span]))
                    ee = run["ee_pos_err_mm"].to_numpy()[span]
                    row[f"ee_mm_{name}"] = float(np.mean(ee)) if joint == "all" and not empty \
                        else float("nan")
                    row[f"dist_deg_{name}"] = float(np.mean(dist[span])) \
                        if dist is not None and not empty else float("nan")
                cyc, tgt = cycles_to_recover(hit[pos:pos + n], here["target_cycles"].to_numpy(),
                                             window, share)
                row["cycles_to_recover"], row["targets_to_recover"] = cyc, tgt
                out.append(row)
            pos += n
    return pd.DataFrame(out, columns=ADAPTATION_COLUMNS)


def adaptation_summary(table):
    """:func:`adaptation` over seeds, per controller, phase, joint and change: means of the
    shares and errors, the seeds recovered of those run, the mean and largest cycles to recover
    of the recovered seeds, and that mean over the controller's own cycles to learn from scratch
    (``ratio_to_scratch``; the first phase's, mean over seeds)."""
    if table.empty:
        return table
    keys = ["controller", "phase", "joint", "change"]
    means = [c for c in table.columns if c.startswith(("reached_", "ee_mm_", "dist_deg_"))]
    g = table.groupby(keys, sort=False)
    out = g[means].mean()
    out["seeds"] = g.size()
    out["recovered"] = g["cycles_to_recover"].count()
    out["cycles_to_recover"] = g["cycles_to_recover"].mean()
    out["cycles_max"] = g["cycles_to_recover"].max()
    out = out.reset_index()
    scratch = table[table["change"] == "scratch"].groupby(["controller", "joint"])[
        "cycles_to_recover"].mean()
    base = [scratch.get((c, j), float("nan")) for c, j in zip(out["controller"], out["joint"],
                                                                 strict=True)]
    with np.errstate(invalid="ignore", divide="ignore"):
        out["ratio_to_scratch"] = out["cycles_to_recover"].to_numpy() / np.asarray(base, dtype=float)
    return out
