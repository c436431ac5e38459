"""The one exception type of the experiment layer: bad user input, reported without a traceback."""

from __future__ import annotations


class ConfigError(ValueError):
    """
    Invalid user input to an experiment (unknown env or algorithm, bad task spec or weights, unknown
    hyperparameter, missing or corrupt file, ...). Raised before anything is written; the CLI prints
    the message and exits with status 2.
    """
