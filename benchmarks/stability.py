"""Hold finished runs to a stability bar: no evaluation of a task, after its first ``--after`` steps,
below ``--bar`` of the task's upper bound.

Reads run folders as ``cpesfa report`` does (finished runs only) and, per run, finds the lowest
normalised evaluation score of each task after its warm-up; per algorithm it lists the seeds, the
lowest score with its env step, and whether every run clears the bar. The late falls of long
single-task Reacher runs (docs/benchmarks.md, "Stability on Reacher at the shipped settings") are
measured with:

    cpesfa benchmark --env reacher --algos cpesfa_sac,sf_sac,sac,sac_relabel --seeds 5 --tasks 1 \\
        --steps-per-task 30000 --eval-freq 1000 --eval-episodes 5 -f logs/collapse
    python benchmarks/stability.py logs/collapse -o stability.json

Writes the records as JSON (``-o``) and prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
from outputs import add_force_argument, refuse_existing, script_provenance

from sb3_cpesfa.experiment.provenance import derived
from sb3_cpesfa.experiment.report import measurement_blocks
from sb3_cpesfa.experiment.run_data import load_benchmark_records
from sb3_cpesfa.experiment.run_scores import RunScores, load_finished_runs


def lowest_after(run: RunScores, after: int) -> tuple[float, int] | None:
    """
    :param run: A scored run.
    :param after: Warm-up of each task in env steps (evaluations at or before it are left out).
    :return: The lowest normalised evaluation score after the warm-up of its task, and its env step;
        ``None`` if no evaluation is past a warm-up.
    """
    data = run.data
    start = data.eval_tasks.astype(np.int64) * data.args.steps_per_task
    late = np.flatnonzero(data.eval_steps - start > after)
    if len(late) == 0:
        return None
    worst = late[np.argmin(run.eval_scores[late])]
    return float(run.eval_scores[worst]), int(data.eval_steps[worst])


def stability(runs: list[RunScores], after: int, bar: float) -> dict[str, Any]:
    """
    :param runs: Scored runs.
    :param after: Warm-up of each task in env steps.
    :param bar: The lowest normalised score allowed after the warm-up.
    :return: Per algorithm its runs' lowest scores and whether all clear the bar.
    """
    algos: dict[str, Any] = {}
    for run in sorted(runs, key=lambda r: (r.data.args.algo, r.data.args.seed or 0)):
        low = lowest_after(run, after)
        entry = algos.setdefault(run.data.args.algo, {"runs": []})
        entry["runs"].append(
            {
                "seed": run.data.args.seed,
                "run_folder": str(run.data.args.run_folder),
                "lowest": None if low is None else round(low[0], 4),
                "at_step": None if low is None else low[1],
                "end_score": round(float(run.end_scores.mean()), 4),
            }
        )
    for entry in algos.values():
        lows = [r["lowest"] for r in entry["runs"] if r["lowest"] is not None]
        entry["lowest"] = min(lows) if lows else None
        entry["clears_bar"] = bool(lows) and min(lows) >= bar
    return {"after_steps": after, "bar": bar, "algorithms": algos}


def markdown(result: dict[str, Any]) -> str:
    """:return: One row per algorithm: each seed's lowest score (at its step) and the verdict."""
    lines = [
        f"| algorithm | lowest score after {result['after_steps']} steps, per seed (at step) | "
        f"all ≥ {result['bar']} |",
        "|---|---|---|",
    ]
    for algo, entry in result["algorithms"].items():
        seeds = ", ".join(
            f"{r['lowest']:.3f} ({r['at_step']})" for r in entry["runs"] if r["lowest"] is not None
        )
        lines.append(f"| {algo} | {seeds} | {'yes' if entry['clears_bar'] else 'no'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("paths", nargs="+", type=Path, help="run folders or folders holding them")
    parser.add_argument("--after", type=int, default=4000, help="warm-up of each task in env steps")
    parser.add_argument("--bar", type=float, default=0.85, help="lowest normalised score allowed after it")
    parser.add_argument("-o", "--output", type=Path, help="write the records as JSON here")
    add_force_argument(parser)
    args = parser.parse_args(argv)
    refuse_existing(parser, args.force, args.output)
    runs, skipped = load_finished_runs(args.paths)
    for run in skipped:
        print(f"skipped {run}", file=sys.stderr)
    result = stability(runs, args.after, args.bar)
    result["command"] = "python benchmarks/stability.py " + " ".join(sys.argv[1:] if argv is None else argv)
    made = script_provenance(None if argv is None else ["stability.py", *argv])
    result["provenance"] = derived(
        made, measurement_blocks(args.paths, load_benchmark_records(args.paths), runs)
    )
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(result, indent=2) + "\n")
    print(markdown(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
