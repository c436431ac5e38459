"""Wall time of the main job, ``cpesfa train --env reacher --tasks 1-9``, and of SB3 SAC on the same schedule.

Runs ``cpesfa train --algo A --env ENV --tasks TASKS --seed S --no-progress`` for each algorithm of
``--algos``, one after the other (never two at once), each as its own process through the installed
``cpesfa`` command, in a temporary log folder that is removed afterwards. Records each process's wall
time (start to exit: imports, env set-up, compiling the gradient step where the default compiles it,
training, evaluations, saving), the seconds its ``learn`` took (the ``N steps in X s`` line) and each
task's wall time and final score (the columns of the final table).

    python benchmarks/main_job_time.py --json docs/results/speed/main_job_time.json

Nothing else should run on the machine meanwhile: the times are the machine's whole attention.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from outputs import add_force_argument, refuse_existing, write_result

#: A task row of ``cpesfa train``'s final table: #, task, w, return, upper bound, score, wall time.
ROW = re.compile(
    r"^│\s*(\d+)\s*│\s*(\S+)\s*│\s*(\[[^\]]*\])\s*│[^│]*│[^│]*│\s*([-\d.]+|—)\s*│\s*([\d.]+) s\s*│\s*$"
)
#: The line with the seconds of ``learn``.
LEARN = re.compile(r"^(\d+) steps in ([\d.]+) s \(([\d.]+) steps/s\)")


def cpesfa_command() -> str:
    """The ``cpesfa`` console script of this Python's environment."""
    found = shutil.which("cpesfa") or str(Path(sys.executable).parent / "cpesfa")
    if not Path(found).is_file():
        raise SystemExit("the cpesfa command is not installed in this environment (pip install -e .)")
    return found


def parse(output: str) -> dict[str, Any]:
    """The per-task rows and the ``learn`` line of ``cpesfa train``'s output."""
    tasks, learn = [], None
    for line in output.splitlines():
        row = ROW.match(line.strip())
        if row:
            number, task, w, score, seconds = row.groups()
            tasks.append(
                {
                    "position": int(number),
                    "task": task,
                    "w": w,
                    "score": None if score == "—" else float(score),
                    "wall_time_s": float(seconds),
                }
            )
        found = LEARN.match(line.strip())
        if found:
            learn = {"steps": int(found.group(1)), "seconds": float(found.group(2))}
    return {"tasks": tasks, "learn": learn}


def time_job(algo: str, env: str, tasks: str, seed: int, folder: Path) -> dict[str, Any]:
    """One ``cpesfa train`` process, timed; its output parsed."""
    args = ["train", "--algo", algo, "--env", env, "--tasks", tasks, "--seed", str(seed), "--no-progress"]
    command = [cpesfa_command(), *args, "-f", str(folder)]
    start = time.perf_counter()
    done = subprocess.run(
        command, capture_output=True, text=True, env={**os.environ, "COLUMNS": "200"}, check=False
    )
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    record: dict[str, Any] = {
        "algo": algo,
        "command": " ".join(["cpesfa", *args]),
        "process_wall_time_s": seconds,
    }
    record.update(parse(done.stdout))
    if not record["tasks"] or record["learn"] is None:
        raise SystemExit(f"could not read the final table of {algo}'s run:\n{done.stdout[-2000:]}")
    record["task_wall_times_s"] = [task["wall_time_s"] for task in record["tasks"]]
    return record


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--algos", default="cpesfa_sac,sac", help="algorithms, comma-separated, run in order")
    parser.add_argument("--env", default="reacher")
    parser.add_argument("--tasks", default="1-9")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", help="write the measurement to this JSON file")
    add_force_argument(parser)
    args = parser.parse_args()
    refuse_existing(parser, args.force, args.json)
    runs = []
    with tempfile.TemporaryDirectory() as folder:
        for algo in [a.strip() for a in args.algos.split(",") if a.strip()]:
            record = time_job(algo, args.env, args.tasks, args.seed, Path(folder))
            runs.append(record)
            shown = ", ".join(f"{t['wall_time_s']:.0f}" for t in record["tasks"])
            print(
                f"{algo}: {record['process_wall_time_s'] / 60:.2f} min in all, learn "
                f"{record['learn']['seconds']:.0f} s; per task (s): {shown}",
                flush=True,
            )
    write_result(args.json, {"runs": runs})


if __name__ == "__main__":
    main()
