"""The progress display shows the package's INFO lines once: itself, or not when logging prints them."""

from __future__ import annotations

import io
import logging
from collections.abc import Iterator

import pytest
from rich.console import Console

from sb3_cpesfa.experiment.progress import PACKAGE_LOGGER, RichProgressCallback

LINE = "compile_update: compiling a test program"


class _Collect(logging.Handler):
    def __init__(self, level: int) -> None:
        super().__init__(level)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


@pytest.fixture
def package_logger() -> Iterator[logging.Logger]:
    """The package's logger, put back as it was (level, handlers, propagation) after the test."""
    logger = logging.getLogger(PACKAGE_LOGGER)
    saved = (logger.level, list(logger.handlers), logger.propagate)
    yield logger
    logger.setLevel(saved[0])
    logger.handlers[:] = saved[1]
    logger.propagate = saved[2]


def _shown_on_console(logger: logging.Logger) -> str:
    """What the display prints of one INFO line logged while it trains."""
    out = io.StringIO()
    callback = RichProgressCallback(schedule=None, tasks=None, console=Console(file=out))  # type: ignore[arg-type]
    handlers = list(logger.handlers)
    callback._show_package_log()
    logging.getLogger(f"{PACKAGE_LOGGER}.common.gradient_step").info(LINE)
    callback._hide_package_log()
    assert logger.handlers == handlers  # nothing of the display's is left on the logger
    return out.getvalue()


def test_the_display_shows_the_lines_when_nothing_else_does(package_logger: logging.Logger) -> None:
    # pytest's own capture handlers sit on the root logger, which lets only WARNING and up through
    assert _shown_on_console(package_logger).count(LINE) == 1
    assert package_logger.level == logging.NOTSET  # the level it raised to INFO is restored


def test_the_display_leaves_the_lines_to_a_logging_configuration(package_logger: logging.Logger) -> None:
    mine = _Collect(logging.INFO)
    package_logger.addHandler(mine)
    package_logger.setLevel(logging.INFO)
    assert LINE not in _shown_on_console(package_logger)
    assert mine.messages == [LINE]


def test_a_handler_that_drops_info_lines_does_not_count(package_logger: logging.Logger) -> None:
    quiet = _Collect(logging.WARNING)
    package_logger.addHandler(quiet)
    package_logger.setLevel(logging.INFO)
    package_logger.propagate = False
    assert _shown_on_console(package_logger).count(LINE) == 1
    assert quiet.messages == []
