"""Reliability probe: bad inputs and interruptions tried through the ``cpesfa`` CLI, handled or not.

Each case is one thing an adversarial user does; it counts as *handled* when the CLI answers as
``docs/reliability.md`` promises:

* bad input (hyperparameter values from ``-params`` or ``-conf``, options, paths, unwritable outputs,
  corrupt files): exit status 2, exactly one ``Error: ...`` line, no traceback, no run folder left;
* a diverging learning rate: exit status 1, one ``Error: ...`` line naming the quantity and the step,
  no traceback, no final model, the checkpoints loadable;
* Ctrl-C / SIGTERM / ``kill -9`` at a random moment (seeded): exit 130 / 143 / killed, then
  ``cpesfa train --resume`` (one or more times) ends with status 0, a final model, every evaluation,
  no temporary file and no monitor row too many;
* corrupt or incomplete checkpoints: ``--resume`` falls back to an older one (status 0) or says why it
  cannot (one ``Error:`` line, status 2);
* a second writer of a run folder: status 2 naming the holder; a full disk (a small tmpfs, where this
  machine lets a private mount namespace mount one): one ``Error:`` line, the checkpoints whole.

The bad-input cases run the CLI in this process (Typer's ``CliRunner``, the same entry point as the
console script); the others run the installed ``cpesfa`` in subprocesses, with real signals.

    python benchmarks/reliability_probe.py --json probe.json

Prints each case that was not handled, and the counts per group.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import random
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from outputs import add_force_argument, refuse_existing, script_provenance

REPO = Path(__file__).resolve().parents[1]
TESTS = REPO / "tests"
CLI = str(Path(sys.executable).parent / "cpesfa")
LINE = "reliability_envs:ReliableLine-v0"
CORRIDOR = "reliability_envs:ReliableCorridor-v0"
#: 600 steps of one task on the 20-step LineEnv, evaluations every 200 steps.
TINY = [
    "--w", "1,0", "--steps-per-task", "600", "--eval-freq", "200", "--eval-episodes", "2", "--seed", "0",
    "--no-progress", "--num-threads", "1", "-params", "policy_kwargs:{net_arch:[16]}", "learning_starts:50",
    "batch_size:32",
]  # fmt: skip


@dataclass
class Case:
    """
    One probe case.

    :param group: Its group in the counts.
    :param name: What was tried.
    :param handled: Whether the CLI answered as promised.
    :param detail: What it did instead (empty when handled).
    """

    group: str
    name: str
    handled: bool
    detail: str = ""


def _env() -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    env["COLUMNS"] = "200"
    return env


def _one_error(status: int, stderr: str, expected: int) -> str:
    """Empty if the answer is exactly one ``Error:`` line with the expected status, else what was wrong."""
    errors = [line for line in stderr.splitlines() if line.startswith("Error:")]
    if "Traceback" in stderr:
        return f"traceback (status {status}): {stderr.strip().splitlines()[-1][:120]}"
    if status != expected:
        return f"status {status}, expected {expected}: {stderr.strip()[-200:]}"
    if len(errors) != 1:
        return f"{len(errors)} Error lines: {stderr.strip()[-200:]}"
    return ""


# --- bad input, in this process -------------------------------------------------------------------

#: (algorithm, env, -params item): wrong types and ranges of hyperparameter values.
BAD_VALUES: list[tuple[str, str, str]] = [
    (algo, env, item)
    for algo, env in (("cpesfa-sac", LINE), ("sac", LINE), ("cpesfa-discrete", CORRIDOR), ("sfdqn", CORRIDOR))
    for item in (
        "batch_size:0", "batch_size:-3", "batch_size:abc", "batch_size:1.5", "gamma:abc", "gamma:2",
        "gamma:-0.1", "learning_rate:-1", "learning_rate:abc", "learning_rate:[1,2]", "buffer_size:0",
        "buffer_size:abc", "learning_starts:-5", "learning_starts:abc", "train_freq:0", "train_freq:abc",
        "gradient_steps:0", "gradient_steps:abc", "tau:5", "tau:abc", "policy_kwargs:{net_arch:[-4]}",
        "policy_kwargs:{net_arch:[0]}", "policy_kwargs:{net_arch:abc}", "policy_kwargs:3",
        "policy_kwargs:{activation_fn:sigmoid}", "seed:abc", "target_update_interval:0",
    )
] + [
    ("cpesfa-sac", LINE, item)
    for item in (
        "ent_coef:abc", "ent_coef:-1", "sf_loss:abc", "policy_kwargs:{repr_dim:-1}",
        "policy_kwargs:{n_critics:0}", "policy_kwargs:{encoder_arch:[-1]}", "use_sde:abc",
        "action_noise:abc", "policy_kwargs:{log_std_init:abc}", "target_entropy:abc",
    )
] + [
    ("sfdqn", CORRIDOR, item)
    for item in ("exploration_fraction:abc", "exploration_final_eps:5", "max_grad_norm:-1")
]  # fmt: skip

#: Other bad ``train`` options.
BAD_OPTIONS: list[list[str]] = [
    ["--env", "reachr"], ["--algo", "cpesfa-sak"], ["--tasks", "1-12"], ["--tasks", "4-2"], ["--tasks", "x"],
    ["--w", "1,0,0"], ["--w", "1,x,0,0"], ["--w", "nan,0,0,0"], ["--steps-per-task", "0"],
    ["--steps-per-task", "-3"], ["--eval-episodes", "0"], ["--eval-freq", "-1"], ["-n", "0"],
    ["--num-threads", "0"], ["--keep-checkpoints", "0"], ["--device", "gpu0"], ["-params", "gamma"],
    ["-params", "lerning_rate:0.1"], ["-params", "policy_kwargs:{foo:1}"], ["-params", "env:1"],
    ["-params", "policy_kwargs:{a:"], ["-params", "!!python/object:os.system 1"],
    ["--algo", "sf-sac", "-params", "policy_kwargs:{repr_dim:8}"], ["--algo", "sac", "--env", "grid-world"],
    ["--env", "CartPole-v1"], ["-conf", "missing.yml"], ["--resume", "nowhere"],
]  # fmt: skip

#: Bad ``-conf`` files: (name, content).
BAD_CONFS: list[tuple[str, str]] = [
    ("a list", "- 1\n- 2\n"),
    ("invalid YAML", "a: [1,\n"),
    ("a python tag", "cpesfa/Reacher-v0: !!python/object/apply:os.system ['true']\n"),
    ("batch_size 0", "cpesfa/Reacher-v0:\n  batch_size: 0\n"),
    ("string gamma", "cpesfa/Reacher-v0:\n  gamma: high\n"),
    ("negative width", "cpesfa/Reacher-v0:\n  policy_kwargs:\n    net_arch: [64, -1]\n"),
    ("unknown key", "cpesfa/Reacher-v0:\n  bach_size: 64\n"),
    ("no entry", "cpesfa/PointMaze-v0:\n  batch_size: 64\n"),
]


def _invoke(args: list[str]) -> tuple[int, str, BaseException | None]:
    from sb3_cpesfa_cli.main import app
    from typer.testing import CliRunner

    result = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
    exception = None if isinstance(result.exception, SystemExit) else result.exception
    return result.exit_code, result.stderr, exception


def _bad_input(group: str, name: str, args: list[str], logs: Path) -> Case:
    status, stderr, exception = _invoke(args)
    if exception is not None:
        return Case(group, name, False, f"{type(exception).__name__}: {exception}"[:200])
    problem = _one_error(status, stderr, 2)
    if not problem and logs.exists() and any(logs.rglob("args.yml")):
        problem = "a run folder was left behind"
    return Case(group, name, not problem, problem)


def bad_input_cases(work: Path) -> Iterator[Case]:
    """Bad hyperparameter values, options and config files for ``train``."""
    sys.path.insert(0, str(TESTS))
    for algo, env, item in BAD_VALUES:
        logs = work / "bad" / "logs"
        args = ["train", "--algo", algo, "--env", env, "--w", "1,0", "--no-progress", "-f", str(logs)]
        yield _bad_input(
            "bad hyperparameter values (-params)", f"{algo} {item}", [*args, "-params", item], logs
        )
    for options in BAD_OPTIONS:
        logs = work / "bad" / "logs"
        yield _bad_input("bad train options", " ".join(options), ["train", "-f", str(logs), *options], logs)
    for name, text in BAD_CONFS:
        logs = work / "bad" / "logs"
        conf = work / "bad.yml"
        conf.write_text(text)
        args = ["train", "--env", "reacher", "--tasks", "1", "-conf", str(conf), "-f", str(logs)]
        yield _bad_input("bad config files (-conf)", name, args, logs)


def output_cases(run: Path, work: Path) -> Iterator[Case]:
    """Unwritable or bad outputs and inputs of ``eval``, ``plot`` and ``report``."""
    blocker = work / "a_file"
    blocker.write_text("not a folder")
    model = next(run.glob("*-v0.zip"))
    broken = work / "broken.zip"
    broken.write_bytes(model.read_bytes()[:500])
    cases = {
        "eval --video under a file": ["eval", str(model), "-n", "1", "--video", str(blocker / "v.gif")],
        "eval --video .avi": ["eval", str(model), "-n", "1", "--video", str(work / "v.avi")],
        "eval --video into /proc": ["eval", str(model), "-n", "1", "--video", "/proc/v.gif"],
        "eval a truncated zip": ["eval", str(broken)],
        "eval a missing model": ["eval", str(work / "missing.zip")],
        "eval -n 0": ["eval", str(model), "-n", "0"],
        "eval --w of the wrong length": ["eval", str(model), "--w", "1,0,0"],
        "plot -o under a file": ["plot", str(run), "-o", str(blocker / "p.png")],
        "plot -o into /proc": ["plot", str(run), "-o", "/proc/p.png"],
        "plot -o a folder": ["plot", str(run), "-o", str(work)],
        "plot a missing run": ["plot", str(work / "missing")],
        "report -o under a file": ["report", str(run), "-o", str(blocker / "r")],
        "report -o a file": ["report", str(run), "-o", str(blocker)],
        "report -o into /proc": ["report", str(run), "-o", "/proc/r"],
    }
    for name, args in cases.items():
        yield _bad_input("unwritable outputs, bad eval/plot/report input", name, args, work / "none")


# --- subprocess cases ---------------------------------------------------------------------------------


def _cpesfa(
    *args: str | os.PathLike[str], cwd: Path, timeout: float = 300
) -> subprocess.CompletedProcess[str]:
    command = [CLI, *(os.fspath(arg) for arg in args)]
    return subprocess.run(command, cwd=cwd, env=_env(), capture_output=True, text=True, timeout=timeout)


def _monitor_rows(folder: Path) -> list[str]:
    path = folder / "0.monitor.csv"
    return path.read_text().splitlines()[2:] if path.is_file() else []


def _complete(folder: Path, total: int = 600) -> str:
    """Empty if the run folder is a complete, clean run, else what is wrong."""
    import numpy as np

    if not any(folder.glob("*-v0.zip")):
        return "no final model"
    with np.load(folder / "evaluations.npz") as data:
        if data["timesteps"].tolist() != list(range(200, total + 1, 200)):
            return f"evaluations at {data['timesteps'].tolist()}"
    if list(folder.glob(".*.tmp")):
        return "temporary files left"
    if (folder / "cpesfa.lock").exists():
        return "lock file left"
    lengths = sum(int(row.split(",")[1]) for row in _monitor_rows(folder))
    if lengths > total:
        return f"monitor rows hold {lengths} steps of {total}"
    for model in folder.glob("rl_model_*_steps.zip"):
        if not zipfile.is_zipfile(model):
            return f"{model.name} is not a zip"
    return ""


def _stop_at_random(
    cwd: Path, folder: Path, signum: int, rows: int, extra: list[str], rng: random.Random
) -> tuple[int, str]:
    """Start a run, send ``signum`` once its monitor has ``rows`` rows plus a random few ms."""
    proc = subprocess.Popen(
        [CLI, "train", "--env", LINE, *TINY, *extra, "--run-folder", str(folder)],
        cwd=cwd,
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while len(_monitor_rows(folder)) < rows and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(rng.uniform(0, 0.3))
    if proc.poll() is None:
        os.kill(proc.pid, signum)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


def _resume_until_done(folder: Path, cwd: Path) -> str:
    for _ in range(3):
        result = _cpesfa("train", "--resume", folder, "--no-progress", cwd=cwd)
        if result.returncode == 2 and "no checkpoint to resume from" in result.stderr:
            return _one_error(result.returncode, result.stderr, 2)  # killed before its first checkpoint
        if result.returncode == 0:
            return _complete(folder)
        if "is finished" in result.stderr:
            return _complete(folder)
        if result.returncode != 130:
            return _one_error(result.returncode, result.stderr, 0) or f"resume: status {result.returncode}"
    return "did not finish in 3 resumes"


def interruption_cases(work: Path, rng: random.Random, repeats: int) -> Iterator[Case]:
    """Ctrl-C, SIGTERM and kill -9 at random moments (during saves too), then resume."""
    kinds = [
        ("SIGINT", signal.SIGINT, {130}),
        ("SIGTERM", signal.SIGTERM, {143}),
        ("kill -9", signal.SIGKILL, {-9}),
    ]
    for k in range(repeats):
        for name, signum, statuses in kinds:
            rows = rng.randint(1, 30)
            extra = ["--save-freq", str(rng.choice([20, 50, 100]))]
            folder = work / f"int_{name.replace(' ', '')}_{k}"
            status, err = _stop_at_random(work, folder, signum, rows, extra, rng)
            label = f"{name} after {rows} episodes ({' '.join(extra)})"
            if status == 0:
                problem = _complete(folder)  # it finished before the signal
            elif status not in statuses or "Traceback" in err:
                problem = f"status {status}: {err.strip()[-200:]}"
            else:
                problem = _resume_until_done(folder, work)
            yield Case("signals at random moments, then --resume", label, not problem, problem)
    folder = work / "final_eval"
    status, err = _stop_at_random(
        work, folder, signal.SIGINT, 30, ["--env", "reliability_envs:SlowEndLine-v0"], rng
    )
    problem = "" if status == 130 and "the run is complete" in err else f"status {status}: {err[-200:]}"
    problem = problem or _complete(folder)
    yield Case(
        "signals at random moments, then --resume", "SIGINT in the final evaluation", not problem, problem
    )
    for k in range(repeats):
        folder = work / f"double_{k}"
        rows, gap = rng.randint(1, 25), rng.uniform(0, 0.05)
        proc = subprocess.Popen(
            [CLI, "train", "--env", LINE, *TINY, "--save-freq", "20", "--run-folder", str(folder)],
            cwd=work, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        while len(_monitor_rows(folder)) < rows and proc.poll() is None:
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGINT)
        time.sleep(gap)
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        bad = proc.returncode not in (0, 130) or "Traceback" in err
        problem = f"status {proc.returncode}: {err[-200:]}" if bad else ""
        problem = problem or (_complete(folder) if proc.returncode == 0 else _resume_until_done(folder, work))
        name = f"two SIGINTs {gap * 1000:.0f} ms apart after {rows} episodes (--save-freq 20)"
        yield Case("signals at random moments, then --resume", name, not problem, problem)


def checkpoint_cases(work: Path) -> Iterator[Case]:
    """Corrupt, truncated and incomplete checkpoints, and leftovers, on --resume."""
    source = work / "ckpt_source"
    # A finished run keeps only its last checkpoint; an interrupted one keeps the last K. The source is
    # a run stopped after its last step: finished with that pruning off, then its final model removed.
    if str(TESTS) not in sys.path:
        sys.path.insert(0, str(TESTS))  # the probe's envs
    training: Any = importlib.import_module("sb3_cpesfa.experiment.training")
    prune = training.prune_checkpoints
    training.prune_checkpoints = lambda folder, keep: None
    try:
        status, stderr, exception = _invoke(
            ["train", "--env", LINE, *TINY, "--save-freq", "100", "--keep-checkpoints", "3",
             "--run-folder", os.fspath(source), "--no-progress"]
        )  # fmt: skip
    finally:
        training.prune_checkpoints = prune
    assert status == 0 and exception is None, stderr
    (source / "ReliableLine-v0.zip").unlink()

    def truncate(path: Path) -> None:
        path.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 3])

    damages: dict[str, Callable[[Path], object]] = {
        "latest model zip truncated": lambda f: truncate(f / "rl_model_600_steps.zip"),
        "latest model zip emptied": lambda f: (f / "rl_model_600_steps.zip").write_bytes(b""),
        "latest buffer truncated": lambda f: truncate(f / "rl_model_replay_buffer_600_steps.pkl"),
        "latest buffer missing": lambda f: (f / "rl_model_replay_buffer_600_steps.pkl").unlink(),
        "latest buffer is garbage": lambda f: (f / "rl_model_replay_buffer_600_steps.pkl").write_bytes(
            b"\x80junk"
        ),
        "stray .tmp files and a stale lock": lambda f: (
            (f / ".rl_model_700_steps.zip.x1.tmp").write_bytes(b"half"),
            (f / "cpesfa.lock").write_text('{"pid": 999999999, "host": "gone"}'),
        ),
    }
    for index, (name, damage) in enumerate(damages.items()):
        folder = work / f"ckpt_{index}"
        shutil.copytree(source, folder)
        damage(folder)
        result = _cpesfa("train", "--resume", folder, "--no-progress", cwd=work)
        problem = _one_error(result.returncode, result.stderr, 0) if result.returncode else _complete(folder)
        if result.returncode == 0 and "Traceback" in result.stderr:
            problem = "traceback"
        yield Case("corrupt or incomplete checkpoints on --resume", name, not problem, problem)
    folder = work / "ckpt_all_bad"
    shutil.copytree(source, folder)
    for model in folder.glob("rl_model_*_steps.zip"):
        model.write_bytes(b"PK junk")
    result = _cpesfa("train", "--resume", folder, "--no-progress", cwd=work)
    problem = _one_error(result.returncode, result.stderr, 2)
    yield Case(
        "corrupt or incomplete checkpoints on --resume", "every checkpoint corrupt", not problem, problem
    )


def divergence_cases(work: Path) -> Iterator[Case]:
    """A diverging learning rate in every algorithm."""
    for algo, env in (("cpesfa-sac", LINE), ("sf-sac", LINE), ("sac", LINE), ("sac-relabel", LINE),
                      ("cpesfa-discrete", CORRIDOR), ("sfdqn", CORRIDOR), ("pesfa", CORRIDOR)):  # fmt: skip
        folder = work / f"nan_{algo}"
        args = ["--algo", algo, "--env", env, "--w", "1,0", "--steps-per-task", "400", "--eval-freq", "0",
                "--eval-episodes", "1", "--seed", "0", "--no-progress", "--save-freq", "100",
                "-params", "learning_starts:150", "batch_size:16", "learning_rate:1e6"]  # fmt: skip
        result = _cpesfa("train", *args, "--run-folder", folder, cwd=work)
        problem = _one_error(result.returncode, result.stderr, 1)
        if not problem and "Non-finite" not in result.stderr:
            problem = "no Non-finite message"
        if not problem and any(folder.glob("*-v0.zip")):
            problem = "a final model was written"
        yield Case("a diverging learning rate", algo, not problem, problem)


def concurrency_cases(work: Path) -> Iterator[Case]:
    """Two writers of one run folder."""
    folder = work / "shared"
    proc = subprocess.Popen(
        [CLI, "train", "--env", "reliability_envs:SlowEndLine-v0", *TINY, "--run-folder", str(folder)],
        cwd=work, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    while not (folder / "cpesfa.lock").exists() and proc.poll() is None:
        time.sleep(0.01)
    attempts: tuple[tuple[str, list[str | Path]], ...] = (
        ("same --run-folder", ["train", "--env", LINE, *TINY, "--run-folder", folder]),
        ("--resume of a running run", ["train", "--resume", folder]),
    )
    for name, args in attempts:
        result = _cpesfa(*args, cwd=work)
        problem = _one_error(result.returncode, result.stderr, 2)
        if not problem and str(proc.pid) not in result.stderr:
            problem = "the holder is not named"
        yield Case("concurrent runs", name, not problem, problem)
    _, err = proc.communicate(timeout=300)
    problem = "" if proc.returncode == 0 else f"the first run: status {proc.returncode}: {err[-200:]}"
    yield Case("concurrent runs", "the first run is unharmed", not problem, problem or _complete(folder))


def disk_full_cases(work: Path) -> Iterator[Case]:
    """A full disk: a small tmpfs in a private mount namespace (where this machine allows it)."""
    for size in ("64k", "192k", "256k", "512k"):
        disk = work / f"disk_{size}"
        disk.mkdir()
        train = shlex.join(
            [CLI, "train", "--env", LINE, *TINY, "--save-freq", "100", "-f", str(disk / "logs")]
        )
        out = work / f"disk_out_{size}"
        script = (
            f"mount -t tmpfs -o size={size} tmpfs {disk} || exit 99; {train} > {out}.stdout 2> {out}.stderr; "
            f"echo $? > {out}.status; cp -r {disk}/logs {out} 2>/dev/null; true"
        )
        done = subprocess.run(
            ["unshare", "-rm", "sh", "-c", script], env=_env(), capture_output=True, timeout=300
        )
        if done.returncode == 99 or not Path(f"{out}.status").exists():
            return  # this machine cannot mount one: not counted
        status = int(Path(f"{out}.status").read_text())
        stderr = Path(f"{out}.stderr").read_text()
        expected = 1 if "training stopped" in stderr.lower() else 2  # a full disk while training: 1
        problem = "" if status == 0 else _one_error(status, stderr, expected)
        if not problem and out.exists() and list(out.rglob(".*.tmp")):
            problem = "temporary files left"
        yield Case("a full disk (tmpfs)", f"{size} tmpfs", not problem, problem)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=3, help="Rounds of random signals (3 cases each).")
    parser.add_argument("--seed", type=int, default=0, help="Seed of the random moments.")
    parser.add_argument("--json", type=Path, help="Write the cases and counts here.")
    add_force_argument(parser)
    args = parser.parse_args()
    refuse_existing(parser, args.force, args.json)
    rng = random.Random(args.seed)
    cases: list[Case] = []
    with tempfile.TemporaryDirectory(prefix="cpesfa-probe-") as tmp:
        work = Path(tmp)
        for source in (
            bad_input_cases(work),
            interruption_cases(work, rng, args.repeats),
            checkpoint_cases(work),
            output_cases(work / "ckpt_source", work),
            divergence_cases(work),
            concurrency_cases(work),
            disk_full_cases(work),
        ):
            for case in source:
                cases.append(case)
                if not case.handled:
                    print(f"NOT HANDLED [{case.group}] {case.name}: {case.detail}", flush=True)
    groups: dict[str, list[int]] = {}
    for case in cases:
        counts = groups.setdefault(case.group, [0, 0])
        counts[0] += 1
        counts[1] += case.handled
    print(f"{'group':<52} {'tried':>5} {'handled':>7}")
    for name, (tried, handled) in groups.items():
        print(f"{name:<52} {tried:>5} {handled:>7}")
    total, handled = len(cases), sum(c.handled for c in cases)
    print(f"{'all':<52} {total:>5} {handled:>7}")
    if args.json is not None:
        record = {"provenance": script_provenance(), "command": shlex.join(sys.argv), "tried": total,
                  "handled": handled, "groups": groups, "cases": [asdict(c) for c in cases]}  # fmt: skip
        args.json.write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
