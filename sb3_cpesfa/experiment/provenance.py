"""Where a result comes from: the ``provenance`` block that every result file of the package and of its
benchmark scripts records — the commit of the code, the command, the CPU, the torch thread count and the
versions of Python and of the libraries.

A result file quoted by the docs holds this block, so a reader can see what was measured, on what, and
run the same command again.
"""

from __future__ import annotations

import platform
import shlex
import subprocess
from collections.abc import Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

#: The ``recorded`` value of a block written by the program that measured the result.
AT_MEASUREMENT = "at measurement"
#: The ``recorded`` value of a block recovered afterwards from the repository's history.
RECOVERED = "recovered from the repository history"
#: The packages whose versions a block records (a package that is not installed is ``None``) and
#: ``cpesfa --version`` prints.
VERSIONED = (
    "sb3-cpesfa",
    "stable-baselines3",
    "sb3-contrib",
    "torch",
    "gymnasium",
    "gymnasium-robotics",
    "mujoco",
    "minigrid",
    "numpy",
)
#: Optional peers, recorded only when installed.
OPTIONAL_PEERS = ("sbx-rl", "jax", "mo-gymnasium", "morl-baselines")
#: The keys every ``provenance`` block holds.
KEYS = ("recorded", "commit", "dirty", "command", "cpu", "torch_threads", "versions")
#: The checkout the package runs from (a git work tree when installed from the repository).
_ROOT = Path(__file__).resolve().parents[2]


def _git(*args: str, root: Path = _ROOT) -> str | None:
    """
    :param args: The arguments of ``git``.
    :param root: The folder to run it in.
    :return: Its output, stripped (``None`` outside a git checkout or when git fails).
    """
    if not (root / ".git").exists():
        return None
    try:
        found = subprocess.run(
            ["git", *args], cwd=root, capture_output=True, text=True, check=True, timeout=10
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return found.stdout.strip()


def git_commit(root: Path = _ROOT) -> str | None:
    """
    :param root: The checkout.
    :return: Its commit (``None`` outside a git checkout).
    """
    return _git("rev-parse", "HEAD", root=root) or None


#: The parts of the checkout that measure: the package (with its configs), the CLI, the benchmark
#: scripts and the project file; changes elsewhere (docs, where results are written; the README) do not
#: make a measurement's code dirty.
CODE_PATHS = ("sb3_cpesfa", "cli", "benchmarks", "pyproject.toml")


def git_dirty(root: Path = _ROOT) -> bool | None:
    """
    :param root: The checkout.
    :return: Whether its tracked files of :data:`CODE_PATHS` differ from the commit (``None`` outside
        a git checkout).
    """
    changes = _git("status", "--porcelain", "--untracked-files=no", "--", *CODE_PATHS, root=root)
    return None if changes is None else bool(changes)


def cpu_model(cpuinfo: Path = Path("/proc/cpuinfo")) -> str | None:
    """
    :param cpuinfo: The kernel's CPU description (Linux).
    :return: The CPU's model name, from ``cpuinfo`` or else :func:`platform.processor`
        (``None`` when neither names it).
    """
    try:
        lines = cpuinfo.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        lines = []
    for line in lines:
        key, _, value = line.partition(":")
        if key.strip() == "model name" and value.strip():
            return value.strip()
    return platform.processor() or None


def versions() -> dict[str, str | None]:
    """
    :return: The version of Python, of each package of :data:`VERSIONED` (``None``: not installed) and
        of each installed package of :data:`OPTIONAL_PEERS`.
    """
    found: dict[str, str | None] = {"python": platform.python_version()}
    for name in (*VERSIONED, *OPTIONAL_PEERS):
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            if name in VERSIONED:
                found[name] = None
    return found


def torch_threads() -> int:
    """:return: The number of threads torch computes on (:func:`torch.get_num_threads`)."""
    import torch as th

    return int(th.get_num_threads())


def command_line(command: Sequence[str] | str) -> str:
    """
    :param command: A command as its arguments, or as one line.
    :return: It as one shell line.
    """
    return command if isinstance(command, str) else shlex.join(command)


def provenance(command: Sequence[str] | str, threads: int | None = None) -> dict[str, Any]:
    """
    The ``provenance`` block of a result measured now, by this process.

    :param command: The command line that measures it (its arguments, or one line).
    :param threads: The torch threads it measures with, when not this process's now (a run that sets
        them later, jobs in processes of their own); ``None``: :func:`torch_threads`.
    :return: The block: ``recorded`` (:data:`AT_MEASUREMENT`), ``commit``, ``dirty`` (whether the
        checkout had uncommitted changes), ``command``, ``cpu``, ``torch_threads`` and ``versions``.
    """
    return {
        "recorded": AT_MEASUREMENT,
        "commit": git_commit(),
        "dirty": git_dirty(),
        "command": command_line(command),
        "cpu": cpu_model(),
        "torch_threads": torch_threads() if threads is None else threads,
        "versions": versions(),
    }


def _one_or_all(values: Sequence[Any]) -> Any:
    """The value when all are equal, else the distinct ones in order (``None`` for none)."""
    distinct: list[Any] = []
    for value in values:
        if value not in distinct:
            distinct.append(value)
    return distinct[0] if len(distinct) == 1 else (distinct or None)


def derived(made: dict[str, Any], measured: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """
    The ``provenance`` block of a result computed from results measured earlier (a report of runs):
    the code, CPU, threads and versions they were measured with, and every command that made it.

    :param made: The block of the command that computes the result now (:func:`provenance`).
    :param measured: The blocks of the measurements it reads (e.g. each ``cpesfa benchmark``'s).
    :return: ``made`` without measurements; else ``commit``, ``cpu``, ``torch_threads`` and ``versions``
        of the measurements (one value when they agree, else the distinct values), ``dirty`` if any
        was, and ``command`` their commands then ``made``'s, one a line.
    """
    if not measured:
        return made
    dirty = [block.get("dirty") for block in measured]
    return {
        "recorded": AT_MEASUREMENT,
        "commit": _one_or_all([block.get("commit") for block in measured]),
        "dirty": None if None in dirty else any(dirty),
        "command": "\n".join([*(str(block["command"]) for block in measured), str(made["command"])]),
        "cpu": _one_or_all([block.get("cpu") for block in measured]),
        "torch_threads": _one_or_all([block.get("torch_threads") for block in measured]),
        "versions": _one_or_all([block.get("versions") for block in measured]),
    }
