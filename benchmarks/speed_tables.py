"""The Markdown tables of docs/benchmarks.md's "Speed" section, from the committed result files.

    python benchmarks/speed_tables.py docs/results/speed

Reads the folder's ``throughput_first_task.json``, ``throughput_later_task.json``,
``throughput_library8.json`` (``benchmarks/throughput.py``), ``main_job_time.json``
(``benchmarks/main_job_time.py``), ``compile_time.json`` (``benchmarks/compile_time.py``),
``discrete_library_cost.json`` and ``sfdqn_compiled.json``, each where it is there, and prints one table
per file; the page quotes them under ``numbers-from-json`` markers, which a test checks.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

#: The en dash of a range, as the docs write it.
DASH = "\u2013"
#: How the tables name the throughput script's rows.
ROWS = {
    "sac": "SB3 SAC",
    "cpesfa_sac": "CPeSFA-SAC, default (compiled step)",
    "cpesfa_sac_eager": "CPeSFA-SAC, `compile_update=False` (eager step)",
    "sbx_sac": "SBX SAC (JAX)",
}


def throughput_table(record: dict[str, Any]) -> str:
    """Median steps/s and the median (range) of the repeats' ratios to SB3 SAC, one row per model."""
    lines = ["| model | steps/s (median) | ratio to SB3 SAC, median (range) |", "|---|---|---|"]
    for algo, median in record["median"].items():
        if algo == "sac":
            lines.append(f"| {ROWS.get(algo, algo)} | {median:.1f} | — |")
            continue
        low, high = record["ratio_ranges"][algo]
        ratio = record["ratios_to_sac"][algo]
        lines.append(f"| {ROWS.get(algo, algo)} | {median:.1f} | {ratio:.3f} ({low:.3f}{DASH}{high:.3f}) |")
    return "\n".join(lines)


def main_job_table(record: dict[str, Any]) -> str:
    """Each run's per-task wall times; then a table of its ``learn`` time and its process's wall time."""
    runs = record["runs"]
    n = len(runs[0]["task_wall_times_s"])
    header = " | ".join(f"task {k + 1}" for k in range(n))
    lines = [f"| algorithm | {header} |", "|---|" + "---|" * n]
    for run in runs:
        lines.append(f"| {run['algo']} | " + " | ".join(f"{t:.1f}" for t in run["task_wall_times_s"]) + " |")
    lines += ["", "| algorithm | `learn` (s) | whole command (s) |", "|---|---|---|"]
    for run in runs:
        lines.append(f"| {run['algo']} | {run['learn']['seconds']:.1f} | {run['process_wall_time_s']:.1f} |")
    return "\n".join(lines)


def compile_table(record: dict[str, Any]) -> str:
    """Seconds to build each program, cache cold and warm."""
    lines = ["| PyTorch's compile cache | first task's program (s) | library program (s) |", "|---|---|---|"]
    for name in ("cold", "warm"):
        lines.append(f"| {name} | {record[name]['first']:.1f} | {record[name]['library']:.1f} |")
    return "\n".join(lines)


def cost_table(record: dict[str, Any]) -> str:
    """Milliseconds per env step of each variant."""
    lines = ["| variant | ms per env step |", "|---|---|"]
    for name, ms in record["ms_per_env_step"].items():
        lines.append(f"| {name} | {ms:.2f} |")
    return "\n".join(lines)


TABLES = {
    "throughput_first_task.json": throughput_table,
    "throughput_later_task.json": throughput_table,
    "throughput_library8.json": throughput_table,
    "main_job_time.json": main_job_table,
    "compile_time.json": compile_table,
    "discrete_library_cost.json": cost_table,
    "sfdqn_compiled.json": cost_table,
}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("folder", type=Path, help="the folder of the result files")
    args = parser.parse_args()
    for name, table in TABLES.items():
        path = args.folder / name
        if path.is_file():
            print(f"{name}:\n\n{table(json.loads(path.read_text(encoding='utf-8')))}\n")


if __name__ == "__main__":
    main()
