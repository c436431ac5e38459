"""The output files of the benchmark scripts: an existing one is never written over unless asked."""

from __future__ import annotations

import argparse
from pathlib import Path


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
