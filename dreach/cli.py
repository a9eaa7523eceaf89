"""The ``dreach`` command line: a thin typer layer over the API (api.py), the spec and the files.

Every :class:`~dreach.exceptions.DreachError` becomes one line on stderr and exit code 2.

One module because every command registers on the one typer ``app`` and shares its option checks,
the resume line and :func:`main`'s one-line errors; each command's work lives in the module it
calls.
"""

from __future__ import annotations

import signal
import sys
import warnings
from pathlib import Path

import typer

from .exceptions import DreachError, OutputError, RobotError, SpecError

MAX_TARGETS = 10_000_000
MAX_SEED = 2**63 - 1
# the network presets (dreach.spec.NETWORK_PRESETS; named here so `--help` needs no pydantic)
NETWORK_PRESET_NAMES = ("paper", "dreach", "graded", "graded_fine", "graded_precise")

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Spiking networks that learn, by dopamine-modulated STDP, to reach targets with a robot arm.",
)


@app.command()
def validate(spec: Path = typer.Argument(..., help="experiment spec (YAML)")) -> None:
    """Check a spec (an experiment, a sweep, or an rl-compare comparison) and print it resolved
    with every default."""
    # deferred: the command's code loads only when it runs, so `dreach --help` starts on typer alone
    import yaml

    from .spec import load_comparison, load_spec, resolved_yaml

    if _is_comparison(spec):
        spec_obj, comp = load_comparison(spec)
        # deferred: the plans' controllers are checked by the agents' own rules (their kinds'
        # defaults), which the spec layer cannot import; loaded only for a comparison spec
        from .agents.rl_compare import check_plans

        check_plans(spec, spec_obj, comp)
        typer.echo(resolved_yaml(spec_obj) + yaml.safe_dump(
            {"comparison": comp.model_dump(mode="json")}, sort_keys=False, default_flow_style=None),
            nl=False)
        return
    spec_obj = load_spec(spec)
    if spec_obj.learner != "snn" or spec_obj.agents:
        # deferred: an agent's controller and the agents section are checked by the agents' own
        # rules (their kinds' defaults), which the spec layer cannot import; loaded only for them
        from .agents.online import check_spec_agents

        # as the commands check them before they run (the rl extra not needed here)
        check_spec_agents(spec_obj, str(spec), extra=False)
    typer.echo(resolved_yaml(spec_obj), nl=False)


def _is_comparison(path: Path) -> bool:
    """Whether a spec file has a ``comparison`` section (an ``rl-compare`` spec); its problems,
    if any, are left to the loaders' one-line errors."""
    # deferred: the spec reader (pydantic) loads only for the commands that read a spec
    from .files.io import read_input
    from .spec import MAX_SPEC_BYTES, parse_yaml

    try:
        data = parse_yaml(read_input(Path(path), "spec", MAX_SPEC_BYTES, SpecError)
                          .decode("utf-8", "replace"), str(path))
    except DreachError:
        return False
    return isinstance(data, dict) and "comparison" in data


@app.command()
def robots(json_out: bool = typer.Option(False, "--json", help="print one JSON object as the last line")) -> None:
    """List the built-in robots: joints, tool frame, limits, speed, sampled reach and dataset box."""
    # deferred: the command's code loads only when it runs, so `dreach --help` starts on typer alone
    import json

    from .urdf.describe import robots_table

    rows = robots_table()
    for row in rows:
        typer.echo(f"{row['name']}: {row['dof']} DoF, base {row['base_link']}, tool {row['tool_link']}, "
                   f"reach {row['reach_m']:.3f} m, box {row['box_text']} | {row['note']}")
        for j in row["joints"]:
            typer.echo(f"    {j['name']}: [{j['lower_deg']:g}, {j['upper_deg']:g}] deg, "
                       f"{j['speed_deg_s']:g} deg/s, home {j['home_deg']:g} deg")
    if json_out:
        typer.echo(json.dumps(rows, sort_keys=True))


@app.command("gen-dataset")
def gen_dataset(
    robot: str | None = typer.Option(None, help="ur5 (default), chain or a built-in robot (dreach "
                                     "robots); not with --spec, whose robot section says"),
    dof: int | None = typer.Option(None, help="joints of a chain robot (1-4096)"),
    n: int = typer.Option(100, help="number of targets to keep"),
    seed: int = typer.Option(0, help="sampling seed"),
    out: Path | None = typer.Option(None, help="output CSV (a .json sidecar goes beside it)"),
    spec: Path | None = typer.Option(None, help="make the train and test sets of this spec"),
    force: bool = typer.Option(False, help="replace existing dataset files (never done otherwise)"),
    goal: str | None = typer.Option(None, help="pose (default) or position: solve the sampled "
                                    "position only, orientation free (a spec: dataset.goal)"),
) -> None:
    """Sample target poses, keep those with a valid IK solution, write CSV + JSON."""
    # deferred: the command's code loads only when it runs, so `dreach --help` starts on typer alone
    from .arms.ik.dataset import generate_dataset, generate_spec_datasets
    from .spec import DatasetSpec, load_spec

    if not 0 <= seed <= MAX_SEED:
        raise DreachError(f"gen-dataset: --seed: allowed 0-{MAX_SEED} (int64), got {seed}")
    if n > MAX_TARGETS:
        raise DreachError(f"gen-dataset: --n: at most {MAX_TARGETS}, got {n}")
    if goal not in (None, "pose", "position"):
        raise DreachError(f"gen-dataset: --goal: got {goal!r}; allowed: pose, position")
    if spec is not None and goal is not None:
        raise DreachError("gen-dataset: --goal: not with --spec (set dataset.goal in the spec)")
    for flag, given in (("--robot", robot), ("--dof", dof)):
        if spec is not None and given is not None:
            raise DreachError(f"gen-dataset: {flag}: not with --spec (its robot section says which "
                              "arm; edit the spec, or give --out instead of --spec)")
    robot = "ur5" if robot is None else robot
    if spec is not None:
        for meta in generate_spec_datasets(load_spec(spec), force=force):
            typer.echo(_dataset_summary(meta))
        return
    if out is None:
        raise DreachError("gen-dataset: --out: an output CSV path is required (or give --spec)")
    _check_robot_option("gen-dataset", robot, chain=True)
    if n <= 0:
        raise DreachError(f"gen-dataset: --n: must be a positive integer, got {n}")
    if robot == "chain" and dof is None:
        raise RobotError("gen-dataset: --dof: required for --robot chain; allowed: 1-4096")
    meta = generate_dataset(robot=robot, dof=dof, n=n, seed=seed, out=out,
                            dataset=DatasetSpec(goal=goal or "pose"), force=force)
    typer.echo(_dataset_summary(meta))


def _check_robot_option(command: str, robot: str, chain: bool) -> None:
    """--robot names ur5, a built-in robot, or (where the command takes one) the chain."""
    # deferred: robots loads numpy and numba; only commands given --robot need it
    from .urdf.describe import BUILTIN

    allowed = list(BUILTIN) + (["chain"] if chain else [])
    if robot not in allowed:
        raise RobotError(f"{command}: --robot: unknown robot {robot!r}; allowed: {', '.join(allowed)}")


def _dataset_summary(meta: dict) -> str:
    return (
        f"{meta['csv']}: kept {meta['kept']} of {meta['tried']} sampled poses "
        f"({meta['rejected']} rejected) in {meta['wall_s']:.2f} s"
    )


@app.command("bench-ik")
def bench_ik(
    robot: str = typer.Option("ur5", help="ur5 or a built-in robot (dreach robots)"),
    n: int = typer.Option(10000, help="random configurations"),
    seed: int = typer.Option(0, help="seed"),
    timeout_ms: float = typer.Option(5.0, help="per-solve time budget; failures count at it"),
    clock: str = typer.Option("wall", help="wall (the protocol's) or cpu (this thread's CPU time)"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object as the last line"),
) -> None:
    """The Trac-IK benchmark protocol: solve rate and solve times."""
    # deferred: the command's code loads only when it runs, so `dreach --help` starts on typer alone
    import json

    from .arms.ik.bench import TRAC_IK_PUBLISHED, run_bench_ik

    _check_robot_option("bench-ik", robot, chain=False)
    if not 0 <= seed <= MAX_SEED:
        raise DreachError(f"bench-ik: --seed: allowed 0-{MAX_SEED} (int64), got {seed}")
    if not 1 <= n <= MAX_TARGETS:
        raise DreachError(f"bench-ik: --n: allowed 1-{MAX_TARGETS}, got {n}")
    if not 0.0 < timeout_ms <= 60000.0:
        raise DreachError(f"bench-ik: --timeout-ms: allowed (0, 60000], got {timeout_ms}")
    if clock not in ("wall", "cpu"):
        raise DreachError(f"bench-ik: --clock: got {clock!r}; allowed: wall, cpu")
    result = run_bench_ik(n=n, seed=seed, timeout_ms=timeout_ms, robot=robot, clock=clock)
    ref = TRAC_IK_PUBLISHED.get(robot)
    ref_text = f" (Trac-IK v1.5.1 publishes {100 * ref[0]:.2f} % / {ref[1]} ms)" if ref else ""
    typer.echo(
        f"bench-ik {robot} ({clock} clock): n={result['n']} solve rate {100 * result['solve_rate']:.2f} % | "
        f"mean {result['mean_ms']:.3f} ms | median {result['median_ms']:.3f} ms | "
        f"p99 {result['p99_ms']:.3f} ms{ref_text}"
    )
    if json_out:
        typer.echo(json.dumps(result, sort_keys=True))


@app.command("check-dataset")
def check_dataset_cmd(
    csv: Path = typer.Argument(..., help="dataset CSV (its .json sidecar beside it)"),
    robot: str | None = typer.Option(None, help="ur5, chain or a built-in robot (dreach robots); "
                                     "default: the one the sidecar names"),
    dof: int | None = typer.Option(None, help="joints of a chain robot (1-4096)"),
) -> None:
    """Load a dataset (columns, values, sha256) and re-check every row with pybullet FK."""
    # deferred: the command's code loads only when it runs, so `dreach --help` starts on typer alone
    from .arms.ik.datafile import check_dataset

    if robot is not None:
        _check_robot_option("check-dataset", robot, chain=True)
    res = check_dataset(csv, robot=robot, dof=dof)
    typer.echo(
        f"{res['csv']}: {res['rows']} rows OK (max {res['fk_by']} FK error "
        f"{res['max_fk_pos_err_m']:.2e} m, {res['max_fk_rot_err_rad']:.2e} rad)"
    )


@app.command("bench-realtime")
def bench_realtime(
    dof: str = typer.Option("1,2,4,6,8,13,16,32,64,128,256,512,1024,2048,4096",
                            help="comma list of DoF (UR5 up to 6, generated chain beyond)"),
    backend: str = typer.Option("numba,nest", help="comma list: numba, nest"),
    threads: str = typer.Option("1,2", help="comma list of thread counts"),
    cycles: int = typer.Option(20, help="timed 150 ms control cycles per row"),
    warmup: int = typer.Option(3, help="untimed cycles before the timed ones"),
    loop: str = typer.Option("snn", help="comma list: snn (network step alone), full (whole cycle)"),
    max_cycle_s: float = typer.Option(2.0, help="stop a row whose cycle takes longer (over_bound)"),
    max_build_s: float = typer.Option(120.0, help="do not build a DoF predicted to take longer"),
    seed: int = typer.Option(0, help="network and target seed"),
    preset: str = typer.Option("paper", help="comma list of network presets: "
                               + ", ".join(NETWORK_PRESET_NAMES)),
    breakdown: bool = typer.Option(False, help="also split each numba snn row's cycle into "
                                   "phases (neurons, sources, delivery, plasticity)"),
    floor: bool = typer.Option(True, help="also time the kernel's neuron update and Poisson draw "
                               "alone: the floor under a joint-cycle"),
    policy: bool = typer.Option(True, help="also time calls of a 7-joint SNNPolicy (default "
                                "preset, frozen) against the floor"),
    replot: Path | None = typer.Option(None, help="measure nothing: write the outputs again from "
                                       "this earlier bench.json (options above ignored)"),
    out: Path = typer.Option(Path("results/bench_realtime"), help="output directory"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object as the last line"),
    overwrite: bool = typer.Option(False, help="replace the outputs of an earlier bench in --out"),
) -> None:
    """Real-time factor against DoF, numba and NEST side by side (paper Fig. 10), with the
    machine's limit beside each figure."""
    # deferred: the command's code loads only when it runs, so `dreach --help` starts on typer alone
    import json

    from . import bench as br

    if replot is not None:
        if out.resolve() == replot.resolve().parent:
            raise DreachError(f"bench-realtime: --out {out}: holds the replotted file {replot}; "
                              "give another directory")
        result = br.load_result(replot)
        paths = br.write_outputs(result, out, br.claim_out_dir(out, f"replot {replot.resolve()}",
                                                               overwrite=overwrite))
        typer.echo(br.format_summary(result["summary"]))
        typer.echo("wrote " + ", ".join(str(p) for p in paths))
        if json_out:
            typer.echo(json.dumps(br.jsonable(result), sort_keys=True))
        return
    config = br.BenchConfig(
        dofs=br.parse_list(dof, "--dof", int), backends=br.parse_list(backend, "--backend"),
        threads=br.parse_list(threads, "--threads", int), loops=br.parse_list(loop, "--loop"),
        cycles=cycles, warmup=warmup, max_cycle_s=max_cycle_s, max_build_s=max_build_s, seed=seed,
        presets=br.parse_list(preset, "--preset"), breakdown=breakdown, floor=floor,
        policy=policy,
    ).check()
    owned = br.claim_out_dir(out, config, overwrite=overwrite)
    result = br.run_bench(config, on_row=lambda row: typer.echo(br.format_row(row)))
    paths = br.write_outputs(result, out, owned)
    typer.echo(br.format_summary(result["summary"]))
    typer.echo("wrote " + ", ".join(str(p) for p in paths))
    if json_out:
        typer.echo(json.dumps(br.jsonable(result), sort_keys=True))
    if result["summary"]["interrupted"]:
        typer.echo("interrupted: the files hold the rows measured before the stop", err=True)
        raise typer.Exit(130)


def _out_dir(spec_obj, out: Path | None) -> Path:
    return out if out is not None else Path(spec_obj.output.dir)


_RESUME: dict[str, str] = {}  # the command that resumes the running one (for an interrupt line)


def _resume_command(command: str, spec: Path, out: Path | None, weights: Path | None = None) -> str:
    text = f"dreach {command} {spec}"
    if weights is not None:
        text += f" --weights {weights}"
    if out is not None:
        text += f" --out {out}"
    _RESUME["command"] = text + " --resume"
    return _RESUME["command"]


def _finish(result) -> None:
    # deferred: experiment loads numba and pandas; only the run commands reach here
    from .runs.experiment import summary_table

    typer.echo(summary_table(result.summary))
    typer.echo(f"wrote {result.out_dir} in {result.wall_s:.1f} s")
    if getattr(result, "realtime", None):
        rt = result.realtime
        typer.echo(f"real-time pacing: {rt['cycles']} cycles of {rt['period_ms']:.0f} ms, "
                   f"{rt['overruns']} overran their budget (worst by {rt['max_late_ms']:.1f} ms)")
    if result.interrupted:
        signum = getattr(result, "signum", None) or signal.SIGINT
        name = signal.Signals(signum).name
        how = f"; resume with: {_RESUME['command']}" if "command" in _RESUME else ""
        if getattr(result, "agent", None) is not None:  # an RL agent's run does not resume
            how = "; an RL agent's learning does not resume: start again with --overwrite"
        typer.echo(f"interrupted by {name}: {result.out_dir} keeps every finished target{how}",
                   err=True)
        raise typer.Exit(128 + signum)


_RESUME_OPT = typer.Option(False, help="continue the interrupted run in the output directory")
_OVERWRITE_OPT = typer.Option(False, help="first remove the files an earlier run wrote in the output "
                              "directory (only those)")
_MAKE_OPT = typer.Option(False, help="generate a missing dataset (gen-dataset --spec) instead of "
                         "refusing")


@app.command()
def train(
    spec: Path = typer.Argument(..., help="experiment spec (YAML)"),
    out: Path | None = typer.Option(None, help="output directory (default: spec output.dir)"),
    progress: bool = typer.Option(True, help="show a progress bar"),
    resume: bool = _RESUME_OPT,
    overwrite: bool = _OVERWRITE_OPT,
    make_datasets: bool = _MAKE_OPT,
) -> None:
    """Learn on the spec's training targets with its schedule; write the weights checkpoint."""
    # deferred: the command's code loads only when it runs, so `dreach --help` starts on typer alone
    from .api import command

    spec_obj, opts = _start("train", spec, out, resume, overwrite, make_datasets)
    _finish(command(spec_obj, "train", _out_dir(spec_obj, out), source=str(spec),
                    show_progress=progress, **opts))


@app.command()
def evaluate(
    spec: Path = typer.Argument(..., help="experiment spec (YAML)"),
    weights: Path = typer.Option(..., help="weights checkpoint (weights.npz from train; agent.zip "
                                 "for an RL controller; read only)"),
    out: Path | None = typer.Option(None, help="output directory (default: spec output.dir)"),
    learning: str | None = typer.Option(None, help="frozen or online (default: the spec's "
                                        "evaluation.learning, frozen unless it says online)"),
    progress: bool = typer.Option(True, help="show a progress bar"),
    resume: bool = _RESUME_OPT,
    overwrite: bool = _OVERWRITE_OPT,
    make_datasets: bool = _MAKE_OPT,
) -> None:
    """Score the test targets from a checkpoint (learning frozen or online), with the IK baseline."""
    # deferred: the command's code loads only when it runs, so `dreach --help` starts on typer alone
    from .api import command

    if learning not in (None, "frozen", "online"):
        raise DreachError(f"evaluate: --learning: got {learning!r}; allowed: frozen, online")
    spec_obj, opts = _start("evaluate", spec, out, resume, overwrite, make_datasets, weights)
    _finish(command(spec_obj, "evaluate", _out_dir(spec_obj, out), source=str(spec), weights=weights,
                    learning=learning, show_progress=progress, **opts))


@app.command()
def run(
    spec: Path = typer.Argument(..., help="experiment spec (YAML)"),
    out: Path | None = typer.Option(None, help="output directory (default: spec output.dir)"),
    progress: bool = typer.Option(True, help="show a progress bar"),
    realtime: bool = typer.Option(False, help="pace every 150 ms cycle to the wall clock"),
    gui: bool = typer.Option(False, help="show the arm in the pybullet GUI (needs a display)"),
    resume: bool = _RESUME_OPT,
    overwrite: bool = _OVERWRITE_OPT,
    make_datasets: bool = _MAKE_OPT,
) -> None:
    """The whole spec: every run seed, train then evaluate, plots and a summary table (a spec
    with a comparison section: what rl-compare runs)."""
    # deferred: the command's code loads only when it runs, so `dreach --help` starts on typer alone
    from .api import command

    if _is_comparison(spec):
        for flag, given in (("--realtime", realtime), ("--gui", gui), ("--make-datasets", make_datasets)):
            if given:
                raise DreachError(f"run: {flag}: not for a comparison spec ({spec}: comparison:); "
                                  "drop it (or run one cell's spec)")
        rl_compare(spec, out, resume, overwrite, progress)
        return

    spec_obj, opts = _start("run", spec, out, resume, overwrite, make_datasets)
    if gui:
        robot = spec_obj.robot.model_copy(update={"gui": True})
        spec_obj = spec_obj.model_copy(update={"robot": robot})
    if spec_obj.sweep is not None:
        # deferred: the sweep's driver (executors, the task store) loads only for a spec with a sweep
        from .sweep import run_sweep

        for flag, given in (("--realtime", realtime), ("--gui", gui)):
            if given:
                raise DreachError(f"run: {flag}: not for a sweep ({spec}: sweep:), whose tasks run "
                                  f"unpaced and headless; drop {flag} or run one cell's spec")
        _finish(run_sweep(spec_obj, _out_dir(spec_obj, out), show_progress=progress, **opts))
        return
    _finish(command(spec_obj, "run", _out_dir(spec_obj, out), source=str(spec),
                    show_progress=progress, realtime=realtime, **opts))


def _check_flags(resume: bool, overwrite: bool) -> None:
    if resume and overwrite:
        raise DreachError("--resume and --overwrite exclude each other; give one")


def _start(command: str, spec: Path, out: Path | None, resume: bool, overwrite: bool,
           make_datasets: bool, weights: Path | None = None) -> tuple:
    """What train, evaluate and run do first: the flags checked, the spec loaded, the resume
    command noted; returns (spec, the keyword arguments every run command takes)."""
    # deferred: spec loads pydantic; `dreach --help` starts on typer alone
    from .spec import load_spec

    _check_flags(resume, overwrite)
    spec_obj = load_spec(spec)
    hint = _resume_command(command, spec, out, weights)
    return spec_obj, {"resume": resume, "overwrite": overwrite, "make_datasets": make_datasets,
                      "resume_hint": f" ({hint})"}


@app.command()
def render(
    run_dir: Path = typer.Argument(..., help="output directory of a finished run"),
    out: Path | None = typer.Option(None, help="FILE.gif or FILE.mp4 (default: RUN_DIR/replay_CONTROLLER.gif)"),
    targets: str | None = typer.Option(None, help="target ids to show, e.g. 0-9,12 (default: all)"),
    controller: str = typer.Option("snn", help="snn, ik, or both (side by side on the test targets)"),
    fps: float = typer.Option(20.0, help="frames per second of the video (1-60)"),
    size: str = typer.Option("480x360", help="WIDTHxHEIGHT in pixels (both: split in two panels)"),
    every: int = typer.Option(1, help="draw every K-th control step"),
    seed: int | None = typer.Option(None, help="which run (default: the spec's first seed)"),
    phase: str | None = typer.Option(None, help="only this phase (default: all; test for ik/both)"),
    overwrite: bool = typer.Option(False, help="replace --out if it exists"),
    renderer: str = typer.Option("tiny", help="tiny (CPU, no display) or egl (OpenGL: a GPU if present)"),
    progress: bool = typer.Option(True, help="show a progress bar"),
) -> None:
    """Replay a finished run from its outputs as a GIF or MP4 (headless pybullet, no simulation)."""
    # deferred: the command's code loads only when it runs, so `dreach --help` starts on typer alone
    from .render import render_run

    res = render_run(run_dir, out, controller=controller, targets=targets, fps=fps, size=size,
                     every=every, seed=seed, phase=phase, overwrite=overwrite,
                     show_progress=progress, renderer=renderer)
    mb = res.out.stat().st_size / 1e6
    typer.echo(f"wrote {res.out}: {res.frames} frames, {mb:.2f} MB; rendered at "
               f"{res.render_fps:.1f} frames/s ({res.wall_s:.1f} s with encoding)")


@app.command("bench-env")
def bench_env(
    n: int = typer.Option(64, help="arms of the vector env"),
    batch: int = typer.Option(16, help="arms of the vector env driven by one batched SNN policy"),
    dof: int = typer.Option(6, help="UR5 joints driven (1-6)"),
    cycles: int = typer.Option(200, help="cycles timed per repeat"),
    repeats: int = typer.Option(3, help="repeats (the best is kept)"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object as the last line"),
) -> None:
    """The Gymnasium interface's cost: an env cycle with the SNN policy against the same cycle in
    the loop, the steps per second of N arms in one vector env against one env, and a batched
    SNN policy's cost per arm-step against one arm's policy."""
    # deferred: the command's code loads only when it runs, so `dreach --help` starts on typer alone
    import json

    from .bench.env import batched_policy, env_vs_loop, vector_speedup

    for name, value, lo, hi in (("--n", n, 1, 4096), ("--batch", batch, 1, 4096), ("--dof", dof, 1, 6),
                                ("--cycles", cycles, 10, 100_000), ("--repeats", repeats, 1, 100)):
        if isinstance(value, bool) or not lo <= value <= hi:
            raise DreachError(f"bench-env: {name}: allowed {lo}-{hi}, got {value}")
    cost = env_vs_loop(dof=dof, cycles=cycles, repeats=repeats)
    typer.echo(f"bench-env: UR5 {dof} DoF, SNN policy (frozen): env {1000 * cost['env_s_per_cycle']:.3f} "
               f"ms per cycle, loop {1000 * cost['loop_s_per_cycle']:.3f} ms: {cost['ratio']:.3f}x")
    vec = vector_speedup(n=n, dof=dof, steps=cycles, repeats=repeats)
    typer.echo(f"bench-env: IK policy: one env {vec['one_env_steps_per_s']:.0f} steps/s, {n} arms in "
               f"one vector env {vec['vector_env_steps_per_s']:.0f} steps/s: {vec['speedup']:.1f}x "
               "on one core")
    bat = batched_policy(n=batch, dof=dof, cycles=cycles, repeats=repeats)
    typer.echo(f"bench-env: SNN policy (preset {bat['preset']}, frozen): one arm's "
               f"{1000 * bat['one_policy_s_per_step']:.3f} ms per step, {batch} arms in one batched "
               f"policy {1000 * bat['batched_policy_s_per_arm_step']:.3f} ms per arm-step: "
               f"{bat['ratio']:.3f}x (vector env with it: {1000 * bat['vector_s_per_arm_step']:.3f} "
               "ms per arm-step)")
    if json_out:
        typer.echo(json.dumps({"env_vs_loop": cost, "vector": vec, "batched_policy": bat},
                              sort_keys=True))


@app.command("rl-compare")
def rl_compare(
    spec: Path = typer.Argument(..., help="experiment spec with a comparison section (YAML)"),
    out: Path | None = typer.Option(None, help="output directory (default: spec output.dir)"),
    resume: bool = _RESUME_OPT,
    overwrite: bool = _OVERWRITE_OPT,
    progress: bool = typer.Option(True, help="report each cell and job on stderr as it ends"),
) -> None:
    """The SNN beside RL agents (stable-baselines3) and the IK controller on the same test targets:
    one table (comparison.csv) and plot of the paper's metrics against environment steps to learn."""
    # deferred: the command's code loads only when it runs, so `dreach --help` starts on typer alone
    from .agents.rl_compare import run_comparison
    from .runs.experiment import summary_table
    from .spec import load_comparison

    _check_flags(resume, overwrite)
    loaded = load_comparison(spec)  # read once: the default --out, then the run itself
    out_dir = _out_dir(loaded[0], out)
    _RESUME["command"] = f"dreach rl-compare {spec} --out {out_dir} --resume"
    table, line = run_comparison(spec, out_dir, resume=resume, overwrite=overwrite, loaded=loaded,
                                 log=(lambda m: typer.echo(m, err=True)) if progress else (lambda m: None))
    typer.echo(summary_table(table))
    typer.echo(line)
    typer.echo(f"wrote {out_dir}")


@app.command("bench-engine", hidden=True, context_settings={"allow_extra_args": True,
                                                             "ignore_unknown_options": True})
def bench_engine_cmd() -> None:
    """Folded into bench-realtime: says which option to use instead."""
    raise DreachError("bench-engine: folded into bench-realtime; use `dreach bench-realtime "
                      "--backend numba --breakdown` (options: docs/benchmarks.md)")


try:  # typer 0.2x vendors click; older ones use click itself
    from typer._click import exceptions as cx
except ImportError:  # pragma: no cover - depends on the installed typer
    import click.exceptions as cx

PATH_OPTIONS = ("--out", "--weights", "--spec", "--replot")


def _check_empty_paths(args: list[str]) -> None:
    """An empty path option would mean the working directory; refuse it (one line)."""
    for i, arg in enumerate(args):
        name, eq, value = arg.partition("=")
        if name in PATH_OPTIONS and ((eq and not value.strip()) or (
                not eq and i + 1 < len(args) and not args[i + 1].strip())):
            raise DreachError(f"{name}: an empty path; give a file or directory name")


MAX_LINE_CHARS = 1000  # an error line never echoes megabytes of what it was given


def _one_line(text: str) -> str:
    """``text`` on one line, cut to MAX_LINE_CHARS (its start and end kept)."""
    line = " ".join(text.splitlines())
    if len(line) <= MAX_LINE_CHARS:
        return line
    half = MAX_LINE_CHARS // 2 - 10
    return f"{line[:half]} [...{len(line) - 2 * half} characters cut...] {line[-half:]}"


def _warning_line(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning as one line on stderr (no source line, no file path of dreach's code)."""
    text = " ".join(str(message).split())
    typer.echo(f"warning: {category.__name__}: {text[:200]}", err=True)


def main() -> None:
    """Entry point: one line on stderr for every user error (exit 2) and every stop by a signal
    (exit 128 + its number: SIGINT 130, SIGTERM 143, SIGHUP 129)."""
    # deferred: io and signals load in main, not on `import dreach.cli` (tests use the app alone)
    from .files.io import input_guard
    from .files.signals import Interrupted, install_signal_handlers

    install_signal_handlers()
    warnings.showwarning = _warning_line  # numpy's and others' warnings: one line, no source
    try:
        _check_empty_paths(sys.argv[1:])
        with input_guard():
            code = app(standalone_mode=False, prog_name="dreach")
        sys.exit(code if isinstance(code, int) else 0)  # as click's standalone mode does
    except cx.NoArgsIsHelpError as exc:
        typer.echo(exc.ctx.get_help() if exc.ctx is not None else "", err=False)
        sys.exit(0)
    except cx.UsageError as exc:  # typer's box becomes one line naming the option
        where = exc.ctx.command_path if exc.ctx is not None else "dreach"
        text = " ".join(exc.format_message().split())
        typer.echo(f"error: {where}: {text} (see {where} --help)", err=True)
        sys.exit(2)
    except cx.ClickException as exc:
        typer.echo("error: " + " ".join(exc.format_message().split()), err=True)
        sys.exit(2)
    except typer.Abort:
        typer.echo("interrupted by SIGINT: no file is left half-written", err=True)
        sys.exit(130)
    except DreachError as exc:
        typer.echo("error: " + _one_line(str(exc)), err=True)  # one line, always
        sys.exit(2)
    except OSError as exc:  # a full disk, a path taken by a directory, no permission
        where = exc.filename or "output"
        typer.echo(f"error: {OutputError(f'{where}: {exc.strerror or exc}')}", err=True)
        sys.exit(2)
    except (KeyboardInterrupt, Interrupted) as exc:
        signum = exc.signum if isinstance(exc, Interrupted) else 2
        how = f"; resume with: {_RESUME['command']}" if "command" in _RESUME else ""
        typer.echo(f"interrupted by {signal.Signals(signum).name}: no file is left half-written"
                   f"{how}", err=True)
        sys.exit(128 + signum)


if __name__ == "__main__":
    main()
