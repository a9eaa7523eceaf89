"""Shared fixtures, and the two test lanes.

``make test`` runs every test (what CI runs). ``make test-fast`` runs ``pytest -m "not slow"``:
everything but the tests marked ``slow``. A test is slow if it is marked so itself, if it needs
NEST (marked ``nest``), or if its file is named in SLOW_FILES or its name in SLOW_TESTS (a file
or test opts in by its name there or by ``pytest.mark.slow``).
"""

from __future__ import annotations

import pytest

# Files whose tests are slow as a whole: resume by killed subprocesses, the Dask cluster, the
# renderer, the property tests (hypothesis), the RL agents, the CLI in subprocesses.
SLOW_FILES = frozenset({
    "test_resume.py", "test_sweep_cluster.py", "test_render.py", "test_garbage.py",
    "test_overwrite_safety.py", "test_nest_bench.py", "test_cli_smoke.py", "test_cli_options.py",
    "test_rl.py", "test_envs.py", "test_api.py",
})
# Tests (by function name, every parametrization) that took 5 s or more in the fast lane here
# (whole runs through the closed loop or the CLI, arms in pybullet, two thread counts).
SLOW_TESTS = frozenset({
    "test_one_and_two_threads_give_identical_runs",
    "test_an_edit_to_a_called_function_recompiles_its_caller",
    "test_evaluate_with_mismatched_weights_is_one_line_exit_2",
    "test_same_spec_and_seed_same_csv_bytes",
    "test_dataset_with_wrong_joint_count_fails_before_simulating", "test_evaluate_learning_modes",
    "test_run_writes_every_output_with_the_documented_columns",
    "test_reward_none_keeps_weights_bit_identical", "test_bench_realtime_owns_its_output_dir",
    "test_a_rerun_is_refused_and_overwrite_removes_only_what_dreach_wrote",
    "test_evaluate_resume_refuses_other_weights", "test_evaluate_never_modifies_its_weights",
    "test_evaluate_resume_refuses_another_learning_mode",
    "test_a_dir_with_files_dreach_did_not_write_is_refused",
    "test_interleaved_order_schema_and_missing_backend",
    "test_failing_row_is_reported_and_ends_its_series_only",
    "test_breakdown_phases_from_switched_off_variants",
    "test_floor_is_measured_on_the_real_kernels_and_can_be_switched_off",
    "test_replot_rewrites_the_outputs_from_an_older_file",
    "test_outputs_cite_only_the_run_and_the_paper",
    "test_every_builtin_has_its_tool_link_in_pybullet",
    "test_command_arms_gives_each_arm_its_own_command_result",
    "test_sweep_runs_every_cell_and_aggregates",
    "test_kept_weights_and_rows_are_those_of_the_cell_run_alone", "test_user_urdf_runs_end_to_end",
    "test_fifty_pose_dataset_is_valid",
    "test_frozen_evaluation_without_traces_scores_the_same_rows",
    "test_runs_side_by_side_score_as_each_run_alone",
    "test_targets_csv_carries_the_threshold_steps_of_the_loop",
    "test_dreach_preset_after_one_target_moves_every_joint_both_ways",
    "test_protocol_solves_every_arm",
    "test_trace_has_every_training_cycle_and_ends_on_the_trained_pathways",
    "test_batched_tracker_equals_reference_loop",
})


def _fast_lane(config) -> bool:
    return (config.option.markexpr or "").replace(" ", "") == "notslow"


def pytest_ignore_collect(collection_path, config):
    """In the fast lane the SLOW_FILES are not even imported (some import torch or NEST)."""
    if collection_path.name in SLOW_FILES and _fast_lane(config):
        return True
    return None


def pytest_collection_modifyitems(config, items):
    slow = pytest.mark.slow
    for item in items:
        name = getattr(item, "originalname", None) or item.name
        if (item.path.name in SLOW_FILES or name in SLOW_TESTS
                or item.get_closest_marker("nest") is not None):
            item.add_marker(slow)


@pytest.fixture
def cli(capsys):
    """``cli(*args)`` runs ``dreach ARGS`` in this process: (exit code, stdout, stderr)."""
    from tiny import run_cli

    return lambda *args: run_cli(capsys, *args)
