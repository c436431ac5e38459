"""The throughput measurement of ``benchmarks/throughput.py`` (CPeSFASAC against SB3 SAC), as read and
drawn by ``cpesfa report``."""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sb3_cpesfa.experiment.errors import ConfigError
from sb3_cpesfa.experiment.figures import new_figure, save_png
from sb3_cpesfa.experiment.scores import DECIMALS

THROUGHPUT_KEYS: dict[str, type | tuple[type, ...]] = {
    "runs": dict,
    "median": dict,
    "ratio": (int, float),
    "threads": int,
    "steps": int,
    "repeats": int,
    "fused_adam": bool,
    "command": str,
}


@dataclass(frozen=True)
class Throughput:
    """
    A throughput measurement of ``benchmarks/throughput.py``.

    :param path: The JSON file.
    :param runs: Steps/s of each repeat, per algorithm.
    :param median: Median steps/s per algorithm.
    :param ratio: The ratio the script reports (CPeSFA-SAC / SAC).
    :param threads: PyTorch threads.
    :param steps: Env steps per repeat.
    :param repeats: Repeats per algorithm.
    :param fused_adam: Whether the fused Adam was used.
    :param command: The command that measured it.
    :param device: The PyTorch device of the SB3 and CPeSFA-SAC models (files from before it was
        recorded: ``cpu``, the only device measured then).
    """

    path: Path
    runs: dict[str, list[float]]
    median: dict[str, float]
    ratio: float
    threads: int
    steps: int
    repeats: int
    fused_adam: bool
    command: str
    device: str = "cpu"

    def to_dict(self) -> dict[str, Any]:
        """:return: The measurement as JSON-ready data."""
        return {
            "file": str(self.path),
            "runs": self.runs,
            "median": self.median,
            "ratio": self.ratio,
            "threads": self.threads,
            "steps": self.steps,
            "repeats": self.repeats,
            "fused_adam": self.fused_adam,
            "command": self.command,
            "device": self.device,
        }


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _check_throughput_types(path: Path, data: dict[str, Any]) -> None:
    for key, kind in THROUGHPUT_KEYS.items():
        value = data[key]
        bad = not isinstance(value, kind) or (kind is not bool and isinstance(value, bool))
        if bad or (kind == (int, float) and not _is_number(value)):
            raise ConfigError(f"{path} is corrupt: {key!r} must be {_type_name(kind)}, got {value!r}.")
    runs, median = data["runs"], data["median"]
    if not runs or not all(isinstance(v, list) and v and all(map(_is_number, v)) for v in runs.values()):
        raise ConfigError(f"{path} is corrupt: 'runs' must map each algorithm to a list of steps/s.")
    if set(median) != set(runs) or not all(map(_is_number, median.values())):
        raise ConfigError(f"{path} is corrupt: 'median' must give one number for each algorithm of 'runs'.")
    if not isinstance(data.get("device", "cpu"), str):
        raise ConfigError(f"{path} is corrupt: 'device' must be a string, got {data['device']!r}.")


def _type_name(kind: type | tuple[type, ...]) -> str:
    names = {dict: "a mapping", int: "an integer", bool: "true or false", str: "a string"}
    return "a number" if isinstance(kind, tuple) else names[kind]


def load_throughput(path: str | os.PathLike[str]) -> Throughput:
    """
    Read and check a throughput file of ``benchmarks/throughput.py``.

    :param path: The JSON file.
    :return: Its content.
    :raises ConfigError: for a missing, invalid or incomplete file.
    """
    file = Path(path)
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise ConfigError(f"Throughput file not found: {file}") from err
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ConfigError(f"{file} is not valid JSON: {err}") from err
    if not isinstance(data, dict):
        raise ConfigError(f"{file} must hold a JSON object (of benchmarks/throughput.py).")
    missing = [key for key in THROUGHPUT_KEYS if key not in data]
    if missing:
        raise ConfigError(
            f"{file} is not a throughput file of benchmarks/throughput.py: it lacks {', '.join(missing)}."
        )
    _check_throughput_types(file, data)
    return Throughput(
        file,
        {str(algo): [float(x) for x in values] for algo, values in data["runs"].items()},
        {str(algo): float(value) for algo, value in data["median"].items()},
        float(data["ratio"]),
        data["threads"],
        data["steps"],
        data["repeats"],
        data["fused_adam"],
        data["command"],
        data.get("device", "cpu"),
    )


def throughput_figure(throughput: Throughput, path: Path) -> Path:
    """
    A bar per algorithm (the median steps/s) with the repeats as dots.

    :param throughput: The measurement.
    :param path: The PNG.
    :return: The PNG's path.
    """
    fig = new_figure(5, 4)
    ax = fig.add_subplot()
    algos = list(throughput.runs)
    x = np.arange(len(algos))
    ax.bar(x, [throughput.median[a] for a in algos], color=[f"C{k % 10}" for k in x], alpha=0.6)
    for k, algo in enumerate(algos):
        values = throughput.runs[algo]
        ax.plot(np.full(len(values), k), values, "o", color="k", markersize=4)
    ax.set_xticks(x, algos)
    ax.set_ylabel("env steps / s")
    ax.set_title(
        f"throughput (median of {throughput.repeats}, {throughput.threads} thread(s), {throughput.device}): "
        f"ratio {throughput.ratio:.{DECIMALS}f}",
        fontsize=10,
    )
    return save_png(fig, path)
