"""The README and docs/ quote their numbers from committed result files, and the README stays short.

A table between ``<!-- numbers-from: PATH -->`` and ``<!-- /numbers-from -->`` quotes a ``summary.json``
of ``cpesfa report`` (PATH relative to the repository's root; several, separated by spaces, for a table
whose rows come from several reports). It has one row per algorithm (or report row) of those files,
and every metric cell, ``mean [low, high]`` or a mean alone, must read as the file's value does when
rounded to the cell's decimals. A cell in parentheses is a note, not a number.

A table between ``<!-- numbers-from-json: PATH -->`` and ``<!-- /numbers-from-json -->`` quotes any
committed JSON result file (several PATHs, separated by spaces, for a table drawn from several): every
``mean [low, high]`` in a row's cells but the first (the row's label) must be one statistic of those
files (an object with that ``mean`` and ``ci``), and every other number a number of the files; a
row of three or more cells that are each one number (a row per task or per step, or one record)
must read, in its order, as part of one list of the files, or be numbers of one object of them.
Each number is written to its decimals (``0.939`` is a value that rounds to 0.939; ``19,472`` is
19472; a minus sign, U+2212 or ``-``, makes it negative). The statistics that
``benchmarks/library_eval.py`` derives from its runs count as numbers of its files.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"<!-- numbers-from: ([^>]+?) -->\n(.*?)<!-- /numbers-from -->", re.S)
#: Column headers of the tables and the summary.json metric each one quotes.
METRICS = {
    "end score": "end_score",
    "auc": "auc",
    "jumpstart": "jumpstart",
    "cumulative avg": "cumulative_average",
    "largest dip after a switch": "largest_dip_after_a_switch",
    "largest dip per run": "largest_dip",
}
#: The en dash and the times sign of a range of ratios as the docs write it.
DASH, TIMES = "\u2013", "\u00d7"
CELL = re.compile(r"^(-?\d+\.\d+) \[(-?\d+\.\d+), (-?\d+\.\d+)\]$")
MEAN = re.compile(r"^-?\d+\.(\d+)$")


def _documents() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def _quoted_tables() -> list[tuple[str, str, str]]:
    """(document, result file, table text) of every quoted table of the README and docs/."""
    found = []
    for doc in _documents():
        for source, table in BLOCK.findall(doc.read_text(encoding="utf-8")):
            found.append((str(doc.relative_to(ROOT)), source, table))
    return found


def _cells(line: str) -> list[str]:
    return [cell.strip() for cell in line.strip().strip("|").split("|")]


#: The env names of a table's ``env`` column (text before any parenthesis) and their ids.
ENV_NAMES = {
    "Reacher": "cpesfa/Reacher-v0",
    "Reacher discrete": "cpesfa/ReacherDiscrete-v0",
    "Point Maze": "cpesfa/PointMaze-v0",
    "Grid World": "cpesfa/GridWorld-v0",
}


def _algorithms(summary: dict[str, Any], env_id: str | None) -> dict[str, dict[str, Any]]:
    """The algorithm rows of a summary.json (of one env's group, if given), by name; without an env a
    name in two groups would be ambiguous."""
    rows: dict[str, dict[str, Any]] = {}
    for group in summary["groups"]:
        if env_id is not None and group["env_id"] != env_id:
            continue
        for name, row in group["algorithms"].items():
            assert name not in rows, f"{name} is in more than one group: give the table an env column"
            rows[name] = row
    return rows


def _find_row(summaries: list[dict[str, Any]], env_id: str | None, name: str) -> dict[str, Any] | None:
    """The row of algorithm ``name`` in the first of the files that has one (for the env, if given)."""
    for summary in summaries:
        rows = _algorithms(summary, env_id)
        if name in rows:
            return rows[name]
    return None


def _column(header: str) -> str:
    """A column header without its CI note or parenthesised detail: ``jumpstart (first 10% ...)``."""
    return re.sub(r"\s*(\[95% ci\]|\(.*\))", "", header.lower()).strip()


def _check_cell(row: dict[str, Any], metric: str, cell: str) -> str | None:
    """What is wrong with one metric cell, or ``None``."""
    stat = row[metric]
    cell = cell.replace("**", "").strip()
    if cell.startswith("("):
        return None  # a note, e.g. "(the same episodes)"
    full = CELL.match(cell)
    if full:
        places = len(full.group(1).split(".")[1])
        low, high = stat["ci"]
        expected = f"{stat['mean']:.{places}f} [{low:.{places}f}, {high:.{places}f}]"
    else:
        mean = MEAN.match(cell)
        assert mean, f"{cell!r} is neither 'mean [low, high]' nor a mean"
        expected = f"{stat['mean']:.{len(mean.group(1))}f}"
    return None if cell == expected else f"{cell}, the file {expected}"


def _check_table(sources: str, table: str) -> list[str]:
    """What is wrong in a quoted table; ``sources``: its files, the first file with a row's algorithm
    giving that row. A first column ``env …`` names each row's env (empty: the row above's)."""
    summaries = [json.loads((ROOT / source).read_text(encoding="utf-8")) for source in sources.split()]
    lines = [line for line in table.splitlines() if line.startswith("|")]
    header = [_column(cell) for cell in _cells(lines[0])]
    first = 1 if header[0].startswith("env") else 0
    env_id = None
    wrong = []
    for line in lines[2:]:
        cells = _cells(line)
        if first and cells[0]:
            env_id = ENV_NAMES[cells[0].split(" (")[0]]
        name = cells[first].strip("*` ")
        row = _find_row(summaries, env_id, name)
        if row is None:
            wrong.append(
                f"row {name!r}: no such algorithm in {sources}" + (f" for {env_id}" if env_id else "")
            )
            continue
        for column, cell in zip(header[first + 1 :], cells[first + 1 :], strict=True):
            if column == "runs":
                if int(cell) != row["runs"]:
                    wrong.append(f"{name} runs: {cell}, the file {row['runs']}")
            elif column in METRICS:
                problem = _check_cell(row, METRICS[column], cell)
                if problem:
                    wrong.append(f"{name} {column}: {problem}")
            else:
                pytest.fail(f"column {column!r} of a table quoting {sources} names no metric of the files")
    return wrong


JSON_BLOCK = re.compile(r"<!-- numbers-from-json: ([^>]+?) -->\n(.*?)<!-- /numbers-from-json -->", re.S)
#: A number as the docs write it: a minus sign (ASCII or U+2212), digits with optional thousands
#: commas, and decimals. A dash between two numbers (an en dash) is a range, not a minus.
NUMBER = re.compile(r"(?<![\w.])([-\u2212]?)(\d{1,3}(?:,\d{3})+|\d+)(?:\.(\d+))?(?![\w])")


def _json_tables() -> list[tuple[str, str, str]]:
    """(document, result files, table text) of every ``numbers-from-json`` block of the README and docs/."""
    return [
        (str(doc.relative_to(ROOT)), source, table)
        for doc in _documents()
        for source, table in JSON_BLOCK.findall(doc.read_text(encoding="utf-8"))
    ]


def _json_numbers(data: Any) -> list[float]:
    """Every number (not a boolean) anywhere in a JSON value."""
    if isinstance(data, bool):
        return []
    if isinstance(data, int | float):
        return [float(data)]
    if isinstance(data, dict):
        return [x for value in data.values() for x in _json_numbers(value)]
    if isinstance(data, list):
        return [x for value in data for x in _json_numbers(value)]
    return []


def _statistics(data: Any) -> list[tuple[float, float, float]]:
    """(mean, low, high) of every object with a ``mean`` and a two-value ``ci`` anywhere in a JSON value."""
    if isinstance(data, list):
        return [stat for value in data for stat in _statistics(value)]
    if not isinstance(data, dict):
        return []
    found = [stat for value in data.values() for stat in _statistics(value)]
    ci = data.get("ci")
    if isinstance(data.get("mean"), int | float) and isinstance(ci, list) and len(ci) == 2 and None not in ci:
        found.append((float(data["mean"]), float(ci[0]), float(ci[1])))
    return found


def _number_lists(data: Any) -> list[list[float]]:
    """Every list of numbers (no booleans) anywhere in a JSON value."""
    if isinstance(data, dict):
        return [found for value in data.values() for found in _number_lists(value)]
    if not isinstance(data, list):
        return []
    found = [x for value in data for x in _number_lists(value)]
    if data and all(isinstance(x, int | float) and not isinstance(x, bool) for x in data):
        found.append([float(x) for x in data])
    return found


def _number_objects(data: Any) -> list[list[float]]:
    """The numbers among the values of every object anywhere in a JSON value, one list per object."""
    if isinstance(data, list):
        return [found for value in data for found in _number_objects(value)]
    if not isinstance(data, dict):
        return []
    found = [found for value in data.values() for found in _number_objects(value)]
    found.append([float(x) for x in data.values() if isinstance(x, int | float) and not isinstance(x, bool)])
    return found


def _of_one_object(row: list[tuple[str, int]], values: list[float]) -> bool:
    """Whether every number of a row is one of ``values`` (one object's numbers), at its decimals."""
    return all(number in _written(values, decimals) for number, decimals in row)


def _reads_as_part_of(row: list[tuple[str, int]], values: list[float]) -> bool:
    """Whether the numbers of a row, in order, are some of ``values`` in their order, at their decimals."""
    position = 0
    for number, decimals in row:
        while position < len(values) and _written([values[position]], decimals) != {number}:
            position += 1
        if position == len(values):
            return False
        position += 1
    return True


#: A statistic as the tables write it: mean [low, high].
STATISTIC = re.compile(r"(-?\d+\.\d+) \[(-?\d+\.\d+), (-?\d+\.\d+)\]")


def _written(values: list[float], decimals: int) -> set[str]:
    """The values as the docs would write them to ``decimals`` places (zero without a sign)."""
    written = set()
    for value in values:
        text = f"{value:.{decimals}f}"
        written.add(text[1:] if text.startswith("-") and float(text) == 0 else text)
    return written


def _numbers_in(cell: str) -> list[tuple[str, int]]:
    """The numbers of a table cell, as written (minus as ``-``, no thousands commas), with their decimals."""
    return [
        (("-" if sign else "") + whole.replace(",", "") + (f".{frac}" if frac else ""), len(frac or ""))
        for sign, whole, frac in NUMBER.findall(cell)
    ]


def _check_json_table(sources: str, table: str) -> list[str]:
    """What is wrong in a ``numbers-from-json`` table: each number that no value of the files reads as."""
    data = [_load(source) for source in sources.split()]
    values = [x for one in data for x in _json_numbers(one)]
    statistics = [stat for one in data for stat in _statistics(one)]
    lists = [found for one in data for found in _number_lists(one)]
    objects = [found for one in data for found in _number_objects(one)]
    by_decimals: dict[int, set[str]] = {}
    wrong = []
    rows = [line for line in table.splitlines() if line.startswith("|")][2:]
    assert rows, f"a table quoting {sources} has no rows"
    for line in rows:
        cells = [cell.replace("**", "") for cell in _cells(line)]
        singles = [_numbers_in(cell) for cell in cells[1:]]
        if len(singles) >= 3 and all(
            len(numbers) == 1 and not STATISTIC.search(cell)
            for numbers, cell in zip(singles, cells[1:], strict=True)
        ):
            row = [n[0] for n in singles]
            if not any(_reads_as_part_of(row, found) for found in lists) and not any(
                _of_one_object(row, found) for found in objects
            ):
                wrong.append(
                    f"{cells[0]}: {' '.join(n[0][0] for n in singles)} is no list nor object of {sources}"
                )
            continue
        for cell in cells[1:]:
            for stat in STATISTIC.finditer(cell):
                places = len(stat.group(1).split(".")[1])
                if tuple(stat.groups()) not in {
                    tuple(f"{x:.{places}f}" for x in known) for known in statistics
                }:
                    wrong.append(f"{cells[0]}: {stat.group(0)} is no statistic (mean [CI]) of {sources}")
            for number, decimals in _numbers_in(STATISTIC.sub(" ", cell)):
                written = by_decimals.setdefault(decimals, _written(values, decimals))
                if number not in written:
                    wrong.append(f"{cells[0]}: {number} (in {cell!r}) is no number of {sources}")
    return wrong


def _load(source: str) -> Any:
    """A result file, with the statistics ``benchmarks/library_eval.py`` derives from its runs when it
    is one of that script's evaluations (``derived``)."""
    data = json.loads((ROOT / source).read_text(encoding="utf-8"))
    runs = data.get("runs") if isinstance(data, dict) else None
    if isinstance(runs, list) and runs and isinstance(runs[0], dict) and "final_actor" in runs[0]:
        return {**data, "derived": _library_eval().evaluation_summary(runs)}
    return data


def _library_eval() -> Any:
    """``benchmarks/library_eval.py`` as a module (its folder on the path for its ``outputs`` import)."""
    import sys

    folder = str(ROOT / "benchmarks")
    if folder not in sys.path:
        sys.path.insert(0, folder)
    import library_eval

    return library_eval


def test_the_readme_quotes_its_headline_table_from_a_committed_file() -> None:
    sources = [source for doc, source, _ in _quoted_tables() if doc == "README.md"]
    assert sources == ["docs/results/reacher_zoo/summary.json"]


#: Every quoted table with its check: report summaries (``numbers-from``) and other JSON files.
QUOTED = [(*quoted, "summary") for quoted in _quoted_tables()] + [
    (*quoted, "json") for quoted in _json_tables()
]


@pytest.mark.parametrize(("doc", "source", "table", "kind"), QUOTED, ids=lambda value: str(value)[:40])
def test_quoted_numbers_are_the_files_numbers(doc: str, source: str, table: str, kind: str) -> None:
    for path in source.split():
        assert (ROOT / path).is_file(), f"{doc} quotes {path}, which is not in the repository"
    wrong = (_check_table if kind == "summary" else _check_json_table)(source, table)
    assert not wrong, f"{doc} quotes numbers {source} does not hold:\n" + "\n".join(wrong)


def test_the_json_check_reads_numbers_as_the_docs_write_them() -> None:
    assert _numbers_in("0.939 (5000), \u22120.29, 19,472 and 0.92\u20130.98; n_critics: 3") == [
        ("0.939", 3),
        ("5000", 0),
        ("-0.29", 2),
        ("19472", 0),
        ("0.92", 2),
        ("0.98", 2),
        ("3", 0),
    ]
    assert _numbers_in("task_3 x2 v0.1") == []
    assert _written([-0.0001, 0.9391, 19472.0], 3) == {"0.000", "0.939", "19472.000"}


def _with_last_digit_changed(table: str, sources: str) -> str:
    """The table with the last digit of its first number outside the row labels (its first number with
    decimals, when it has one) raised by one (9 becomes 0), skipping a number whose changed value is
    itself a value of the files (no check could tell it from the file's)."""
    values = [x for source in sources.split() for x in _json_numbers(_load(source))]
    lines = table.splitlines()
    rows = [i for i, line in enumerate(lines) if line.startswith("|") and i >= 2]
    for wanted in (lambda m: bool(m.group(3)), lambda m: True):
        for i in rows:
            label, rest = lines[i].split("|", 2)[1:]
            for match in NUMBER.finditer(rest):
                if not wanted(match):
                    continue
                end = match.end() - 1
                changed = rest[:end] + str((int(rest[end]) + 1) % 10) + rest[end + 1 :]
                (number, decimals), *_ = _numbers_in(changed[match.start() : match.end()])
                if number not in _written(values, decimals):
                    return "\n".join([*lines[:i], f"|{label}|{changed}", *lines[i + 1 :]])
    pytest.fail("the table has no number to change")


@pytest.mark.parametrize(("doc", "source", "table"), _json_tables(), ids=lambda value: str(value)[:40])
def test_a_changed_digit_in_a_json_quoted_table_is_caught(doc: str, source: str, table: str) -> None:
    """One digit changed in a number of a quoted table fails the check."""
    assert _check_json_table(source, _with_last_digit_changed(table, source)), doc


def test_a_changed_number_is_caught() -> None:
    """The check reads every cell: one digit changed in the README's table fails it."""
    _, source, table = next(t for t in _quoted_tables() if t[0] == "README.md")
    changed = table.replace("0.900 [0.891, 0.909]", "0.899 [0.891, 0.909]", 1)
    assert changed != table
    assert any("end score" in line for line in _check_table(source, changed))


# --- the README: short, lists and tables rather than long prose -----------------------------------


def _prose_paragraphs(text: str) -> list[list[str]]:
    """Runs of consecutive lines of running prose: outside code blocks, not a table, list, heading,
    image or comment, and not a list item's continuation."""
    paragraphs: list[list[str]] = []
    current: list[str] = []
    in_code = in_list = False
    for line in text.splitlines():
        if line.startswith("```"):
            in_code = not in_code
            current = []
            continue
        stripped = line.strip()
        if in_code or not stripped:
            in_list = False if not stripped else in_list
            current = []
            continue
        if re.match(r"([*-]|\d+\.) ", stripped):
            in_list = True
        if in_list or stripped[0] in "|#!<":
            current = []
            continue
        if not current:
            paragraphs.append(current)
        current.append(line)
    return paragraphs


def test_the_readme_is_short() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 200
    long = [p for p in _prose_paragraphs(text) if len(p) > 6]
    assert not long, "README paragraphs over six lines:\n\n" + "\n\n".join("\n".join(p) for p in long)


def test_the_prose_check_sees_a_long_paragraph() -> None:
    text = "# Title\n\n" + "a line of prose\n" * 7 + "\n* a list\n  continued\n"
    assert [len(p) for p in _prose_paragraphs(text)] == [7]


# --- numbers quoted in prose: the main job and the library ---------------------------


def test_the_readmes_main_job_time_is_the_timed_job() -> None:
    """The README's wall time of the main job and of SB3 SAC on its schedule: main_job_time.json's."""
    timed = json.loads((ROOT / "docs" / "results" / "speed" / "main_job_time.json").read_text())
    runs = {run["algo"]: run for run in timed["runs"]}
    readme = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())
    ours, sac = runs["cpesfa_sac"]["process_wall_time_s"], runs["sac"]["process_wall_time_s"]
    assert f"took {ours / 60:.1f} min" in readme
    assert f"SB3 SAC on the same schedule {sac / 60:.1f} min" in readme


def test_the_main_job_figures_are_its_recorded_output() -> None:
    """The install page's main-job time and scores are those of its output.txt."""
    output = (ROOT / "docs" / "results" / "main_job" / "output.txt").read_text(encoding="utf-8")
    seconds = re.search(r"45000 steps in ([\d.]+) s \(([\d.]+) steps/s\)", output)
    assert seconds is not None
    scores = TASK_ROW.findall(output)
    assert len(scores) == 9
    install = " ".join((ROOT / "docs" / "install.md").read_text(encoding="utf-8").split())
    assert f"45000 steps in {seconds.group(1)} s ({seconds.group(2)} steps/s)" in install
    assert ", ".join(scores[:-1]) + f" and {scores[-1]}" in install


def test_the_readmes_library_figures_are_the_transfer_results() -> None:
    """The README's library figures: the share of highest validation mean between GPI and policy
    switching, its scores zero-shot from tasks 1 to 4 (nine seeds) and after tasks 1 to 9 on the nine
    tasks (five seeds), and the peers' from the transfer summaries; its CIs are apart from GPI-PD's."""
    transfer = ROOT / "docs" / "results" / "transfer"

    def summary(*parts: str) -> dict[str, Any]:
        return json.loads(transfer.joinpath(*parts).read_text(encoding="utf-8"))

    def mean(run: dict[str, Any], measure: str) -> str:
        return f"{run['measures'][measure]['mean']:.3f}"

    validation = summary("switching_share", "validation.json")["summary"]
    share = max(validation, key=lambda key: validation[key]["mean"])
    test, after_nine = summary("switching_share", "test.json"), summary("switching_share", "nine.json")
    nine = summary("reacher_nine", "summary.json")
    four = summary("zero_shot_pooled", "summary.json")["seeds_0_8"]
    ours_four, ours_nine = test["summary"][share], after_nine["summary"][share]
    peer_four, peer_nine = (
        four["measures"]["gpi_pd_zero_shot"],
        nine["cpesfa_sac_gpi_pd"]["measures"]["gpi_pd_zero_shot"],
    )
    assert ours_four["ci"][0] > peer_four["ci"][1] and ours_nine["ci"][0] > peer_nine["ci"][1]
    assert ours_four["runs"] == len(four["seeds"]) == 9 and ours_nine["runs"] == 5
    readme = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())
    assert (
        f"`gpi_predict(obs, w, switching={float(share):g})` (between GPI and policy switching, the share "
        "chosen on validation weights) leads every peer with CIs apart: zero-shot on ten weights never "
        f"trained, from tasks 1\N{EN DASH}4, {ours_four['mean']:.3f} against morl-baselines' GPI-PD's "
        f"{peer_four['mean']:.3f} (9 seeds each); after the nine tasks, on them, {ours_nine['mean']:.3f} "
        f"against GPI-PD's {peer_nine['mean']:.3f} and one critic per stored policy's "
        f"{mean(nine['sf_sac_gpi'], 'zero_shot')} (5 seeds each), where the current actor keeps "
        f"{mean(nine['cpesfa_sac_gpi_pd'], 'actor_zero_shot')}"
    ) in readme


TRANSFER_BLOCK = re.compile(r"<!-- transfer-table: ([^>]+?) -->\n(.*?)<!-- /transfer-table -->", re.S)


def test_transfer_tables_are_their_summaries() -> None:
    """A table between ``<!-- transfer-table: PATH -->`` markers is the one that
    ``benchmarks/transfer_seeds.py --table`` makes of the summary.json at PATH."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("transfer_seeds", ROOT / "benchmarks" / "transfer_seeds.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    found = [
        (doc, m) for doc in _documents() for m in TRANSFER_BLOCK.finditer(doc.read_text(encoding="utf-8"))
    ]
    assert found, "no transfer table in the docs"
    for doc, match in found:
        summary = json.loads((ROOT / match.group(1)).read_text(encoding="utf-8"))
        assert match.group(2) == module.markdown_table(summary), doc


#: A task row of ``cpesfa train``'s final table: #, task, w, return, upper bound, score (then, from
#: when the table has it, the task's wall time).
TASK_ROW = re.compile(r"^│ *\d+ *│[^│]*│[^│]*│[^│]*│[^│]*│ *([-\d.]+) *│(?:[^│]*│)?$", re.M)


def _final_scores(output: Path) -> list[str]:
    """The final score of each task in the table ``cpesfa train`` printed."""
    return TASK_ROW.findall(output.read_text(encoding="utf-8"))


def test_the_learning_check_table_is_its_runs_outputs() -> None:
    """docs/results/learning_check/README.md: each job's row is the final scores its output.txt printed
    (the mean their mean), and the 5-seed row the end scores of the report it names."""
    folder = ROOT / "docs" / "results"
    runs = {
        "Reacher, `a24ecd0`": folder / "learning_check" / "reacher" / "output.txt",
        "Reacher, `fa2e61e`": folder / "learning_check" / "reacher_fa2e61e" / "output.txt",
        "Reacher discrete, `a24ecd0`": folder / "learning_check" / "reacher_discrete" / "output.txt",
    }
    rows = {
        _cells(line)[0]: _cells(line)[1:]
        for line in (folder / "learning_check" / "README.md").read_text(encoding="utf-8").splitlines()
        if line.startswith("| Reacher")
    }
    for prefix, output in runs.items():
        (cells,) = [cells for label, cells in rows.items() if label.startswith(prefix)]
        scores = _final_scores(output)
        assert len(scores) == 9 and cells[:9] == scores, prefix
        assert cells[9] == f"{sum(float(x) for x in scores) / 9:.3f}", prefix
    (cells,) = [cells for label, cells in rows.items() if label.startswith("Reacher discrete, 5 seeds")]
    zoo = _load("docs/results/reacher_discrete_zoo/summary.json")["groups"][0]["algorithms"][
        "cpesfa_discrete"
    ]
    assert cells[:9] == [f"{x:.3f}" for x in zoo["end_score_per_task"]]
    low, high = zoo["end_score"]["ci"]
    assert cells[9] == f"{zoo['end_score']['mean']:.3f} [{low:.3f}, {high:.3f}]"
