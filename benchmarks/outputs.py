"""The output files of the benchmark scripts: an existing one is never written over unless asked."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sb3_cpesfa.experiment.provenance import provenance


def add_force_argument(parser: argparse.ArgumentParser) -> None:
    """
    Add ``--force``, which lets the script replace output files that exist (see :func:`refuse_existing`).

    :param parser: The script's parser.
    """
    parser.add_argument("--force", action="store_true", help="replace the output file if it exists")


def refuse_existing(parser: argparse.ArgumentParser, force: bool, *paths: str | Path | None) -> None:
    """
    Stop with a usage error (exit 2) before any work when an output file exists and ``--force`` was not
    given: a measurement of hours must not replace another one's results without a word.

    :param parser: The script's parser (given :func:`add_force_argument`).
    :param force: The value of ``--force``.
    :param paths: The output files (``None``: not asked for).
    """
    for path in paths:
        if path is not None and Path(path).exists() and not force:
            parser.error(f"{path} exists; choose another file name, or give --force to replace it")


def script_provenance(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """
    The ``provenance`` block of a result a benchmark script measures now
    (:func:`~sb3_cpesfa.experiment.provenance.provenance`), its command written as run from the
    repository's root.

    :param argv: The script's command line (default: :data:`sys.argv`).
    :return: The block.
    """
    args = list(sys.argv if argv is None else argv)
    return provenance(["python", f"benchmarks/{Path(args[0]).name}", *args[1:]])


def write_result(path: str | Path | None, record: dict[str, Any]) -> None:
    """
    Write ``record`` with its ``provenance`` block first (:func:`script_provenance`) as indented JSON
    to ``path`` (its folder made when missing); nothing when ``path`` is ``None``.

    :param path: The output file (checked by :func:`refuse_existing` before the work).
    :param record: The measurement.
    """
    if path is None:
        return
    text = json.dumps({"provenance": script_provenance(), **record}, indent=2) + "\n"  # before the file
    Path(path).parent.mkdir(parents=True, exist_ok=True)  # is emptied: it may be a tracked one replaced
    Path(path).write_text(text, encoding="utf-8")
