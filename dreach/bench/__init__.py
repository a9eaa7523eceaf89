"""``dreach bench-realtime``: seconds per 150 ms cycle against DoF, numba and NEST interleaved,
with the machine's limit beside each figure and, as an option, where the numba cycle's time goes.

plan (what to measure, in which order), machine (CPU clock, memory), measure (timing the engines),
rows (the one row schema), summary (series, ratios, goals), report (files and printed lines).
"""

from .measure import BackendMissing, bench_one, load_engine, predicted_over, run_bench, variant_spec
from .plan import BACKENDS, LOOPS, BenchConfig, parse_list, plan
from .report import (
    OUTPUT_FILES,
    claim_out_dir,
    format_row,
    format_summary,
    jsonable,
    load_result,
    markdown_table,
    write_outputs,
)
from .rows import ROW_FIELDS, empty_row
from .summary import fit_line, series_name, summarize

__all__ = [
    "BACKENDS", "LOOPS", "OUTPUT_FILES", "ROW_FIELDS", "BackendMissing", "BenchConfig", "bench_one",
    "claim_out_dir", "empty_row", "fit_line", "format_row", "format_summary", "jsonable",
    "load_engine", "load_result", "markdown_table", "parse_list", "plan", "predicted_over", "run_bench",
    "series_name", "summarize", "variant_spec", "write_outputs",
]
