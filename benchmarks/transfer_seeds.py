"""Transfer over seeds: the ``transfer.json`` files of several ``cpesfa transfer`` runs, one per seed.

Reads ``<folder>/<name>/seed_<k>/transfer.json`` for every ``name`` given, and writes one summary: for
each name and measure (``zero_shot``, ``actor_zero_shot``, ``gpi_pd_zero_shot``, ...) the mean over seeds
of each seed's mean score over the weights with a bootstrap CI over seeds, the mean over seeds of each
seed's worst weight, and the mean score of every weight over seeds; for the measures whose episodes
the model's critic also valued (``value_estimates`` beside ``discounted_returns``), the value error:
each seed's mean over the weights of ``|Q(s0, a0) - measured discounted return|`` (in the units of
the discounted return), its mean over seeds with a bootstrap CI (``value_error``).

    python benchmarks/transfer_seeds.py docs/results/transfer/reacher cpesfa_sac_gpi_pd sf_sac_gpi \\
        --json docs/results/transfer/reacher/summary.json

A name ``LABEL=A+B`` pools the seeds of the run folders ``A`` and ``B`` (paths under ``folder``) into one
entry ``LABEL``, with the measures that every one of those runs holds, or with those a ``:m1,m2``
suffix names; the folders must hold different seeds and the same weights:

    python benchmarks/transfer_seeds.py docs/results/transfer \\
        gpi_pd=reacher/cpesfa_sac_gpi_pd+zero_shot_pooled/cpesfa_sac_gpi_pd:gpi_pd_zero_shot \\
        --json pooled.json

``--table`` prints the summary as the Markdown table that docs/results/transfer/README.md shows
(:func:`markdown_table`; a test checks that the page's table is the one of its summary.json).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from sb3_cpesfa.experiment.provenance import provenance
from sb3_cpesfa.experiment.scores import bootstrap_ci
from sb3_cpesfa.experiment.transfer import MEASURES

#: The key of the summary's own provenance block (the other keys are run names).
PROVENANCE = "provenance"


def seed_files(folder: Path, name: str) -> list[Path]:
    """:return: The ``transfer.json`` of each seed of ``name``, by seed."""
    files = sorted(folder.glob(f"{name}/seed_*/transfer.json"), key=seed_of)
    if not files:
        raise SystemExit(f"no {folder / name}/seed_*/transfer.json")
    return files


def seed_of(path: Path) -> int:
    """:return: The seed of a ``<name>/seed_<k>/transfer.json``."""
    return int(path.parent.name.removeprefix("seed_"))


def entry_files(folder: Path, name: str) -> tuple[str, list[Path], list[str] | None]:
    """
    :param name: A run folder's name, or ``LABEL=A+B+...[:m1,m2]`` to pool the seeds of several run
        folders (and keep the measures named).
    :return: The entry's label, the ``transfer.json`` of each of its seeds (by seed) and the measures
        to keep (``None``: all that every run holds).
    """
    label, pooled, spec = name.partition("=")
    if not pooled:
        return name, seed_files(folder, name), None
    parts, _, kept = spec.partition(":")
    measures = kept.split(",") if kept else None
    if not label or not all(parts.split("+")) or (measures is not None and not all(measures)):
        raise SystemExit(
            f"{name!r}: a pooled entry is LABEL=FOLDER+FOLDER, or LABEL=FOLDER+FOLDER:MEASURE,MEASURE "
            f"(run folders under {folder})"
        )
    files = sorted((path for part in parts.split("+") for path in seed_files(folder, part)), key=seed_of)
    seeds = [seed_of(path) for path in files]
    if len(set(seeds)) != len(seeds):
        raise SystemExit(f"{name!r}: the pooled run folders share a seed; pool runs of different seeds")
    return label, files, measures


def made_by(run: dict[str, Any]) -> dict[str, Any]:
    """:return: The provenance block of a ``transfer.json`` (its top-level keys in files without one)."""
    return run.get("provenance", run)


def runs_of(summary: dict[str, Any]) -> dict[str, Any]:
    """:return: The entries of a summary by run name, without its own provenance block."""
    return {name: entry for name, entry in summary.items() if name != PROVENANCE}


def summary_of(files: list[Path], kept: list[str] | None = None) -> dict[str, Any]:
    """
    The summary over seeds of one name's runs (see the module docstring).

    :param files: The runs' ``transfer.json``, one per seed.
    :param kept: The measures to summarise (``None``: every measure all the runs hold).
    """
    runs = [json.loads(path.read_text(encoding="utf-8")) for path in files]
    weights = [[tuple(row["w"]) for row in run["weights"]] for run in runs]
    if any(w != weights[0] for w in weights):
        raise SystemExit(f"the runs of {files[0].parent.parent} did not evaluate the same weights")
    # a run of an earlier version recorded no share: it switched by policy switching (share 1)
    shares = {
        float(run.get("switching_share") or 1.0) for run in runs if "switching_zero_shot" in run["summary"]
    }
    if len(shares) > 1:
        raise SystemExit(
            f"the runs of {files[0].parent.parent} switched at different shares "
            f"({', '.join(map(str, sorted(shares)))}): summarise the runs of each share on their own"
        )
    shared = [m for m in runs[0]["summary"] if all(m in run["summary"] for run in runs)]
    missing = sorted(set(kept or ()) - set(shared))
    if missing:
        raise SystemExit(f"not every run of {files[0].parent.parent} holds the measures {', '.join(missing)}")
    measures: dict[str, Any] = {}
    for measure in [m for m in shared if kept is None or m in kept]:
        per_seed = np.array([[row["scores"][measure] for row in run["weights"]] for run in runs], dtype=float)
        means = per_seed.mean(axis=1)
        ci = bootstrap_ci(means)
        measures[measure] = {
            "mean": float(means.mean()),
            "ci": None if ci is None else [float(ci[0]), float(ci[1])],
            "worst": float(per_seed.min(axis=1).mean()),
            "per_seed_mean": means.tolist(),
            "per_weight_mean": per_seed.mean(axis=0).tolist(),
        }
        error = value_error(runs, measure)
        if error is not None:
            measures[measure]["value_error"] = error
    first = runs[0]
    return {
        "algo": first["algo"],
        "env": first["env"],
        "trained": first["trained"]["task_weights"],
        "steps_per_task": first["trained"]["steps_per_task"],
        "seeds": [run["seed"] for run in runs],
        "commits": sorted({str(made_by(run)["commit"]) for run in runs}),
        "commands": [run["command"] for run in runs],
        "versions": made_by(first)["versions"],
        "weights": [list(w) for w in weights[0]],
        "sources": [row["source"] for row in first["weights"]],
        "distances": [row["distance_to_trained"] for row in first["weights"]],
        "measures": measures,
        **({"switching_share": shares.pop()} if shares - {1.0} else {}),
    }


def value_error(runs: list[dict[str, Any]], measure: str) -> dict[str, Any] | None:
    """
    The critic's value error on ``measure``'s episodes: per seed the mean over the weights of
    ``|mean Q(s0, a0) - mean discounted return|``; over seeds its mean with a bootstrap CI. ``None``
    when the runs hold no value estimates for the measure.
    """
    per_seed = []
    for run in runs:
        rows = [row.get(measure) for row in run["weights"]]
        if any(not isinstance(row, dict) or "value_estimates" not in row for row in rows):
            return None
        errors = [abs(np.mean(row["value_estimates"]) - np.mean(row["discounted_returns"])) for row in rows]
        per_seed.append(float(np.mean(errors)))
    ci = bootstrap_ci(np.array(per_seed))
    return {
        "mean": float(np.mean(per_seed)),
        "ci": None if ci is None else [float(ci[0]), float(ci[1])],
        "per_seed": per_seed,
    }


#: How the table names the zero-shot measures of a transfer.json (the others: as ``cpesfa transfer`` does).
MEASURE_NAMES = {
    "zero_shot": "GPI",
    "switching_zero_shot": "policy switching",
    "actor_zero_shot": "current actor alone",
    "gpi_pd_zero_shot": "GPI-PD (morl-baselines), trained beside",
}


def measure_name(measure: str, share: float | None = None) -> str:
    """
    :param measure: A measure of ``transfer.json``.
    :param share: The share of policy switching of its runs' switching measure (``None`` or 1: policy
        switching).
    :return: How the tables name it (:data:`MEASURE_NAMES`, else ``cpesfa transfer``'s label).
    """
    if measure == "switching_zero_shot" and share is not None and share < 1:
        return f"GPI and policy switching at share {share:g}"
    return MEASURE_NAMES.get(measure) or MEASURES.get(measure, measure)


def markdown_table(summary: dict[str, Any]) -> str:
    """
    :param summary: What :func:`summary_of` gives, by run name.
    :return: One row per run name and measure: mean zero-shot score over the weights [95% bootstrap CI
        over seeds], the mean over seeds of the worst weight's score, and the seeds; then
        :func:`weights_table`.
    """
    lines = [
        "| runs | algorithm | acting | mean score [95% CI over seeds] | worst weight (seed mean) | seeds |",
        "|---|---|---|---|---|---|",
    ]
    for name, entry in runs_of(summary).items():
        for measure, values in entry["measures"].items():
            ci = values["ci"]
            shown = f"{values['mean']:.3f}" + ("" if ci is None else f" [{ci[0]:.3f}, {ci[1]:.3f}]")
            acting = measure_name(measure, entry.get("switching_share"))
            seeds = len(entry["seeds"])
            lines.append(
                f"| {name} | {entry['algo']} | {acting} | {shown} | {values['worst']:.3f} | {seeds} |"
            )
    return "\n".join(lines) + "\n\n" + weights_table(summary)


def weights_table(summary: dict[str, Any]) -> str:
    """
    :param summary: What :func:`summary_of` gives, by run name (the same weights in every run).
    :return: One row per weight, nearest to the trained tasks first: its source, its distance to the
        nearest trained task and each run's and measure's score, mean over seeds.
    """
    runs = runs_of(summary)
    first = next(iter(runs.values()))
    columns = [(name, m) for name, entry in runs.items() for m in entry["measures"]]
    header = " | ".join(
        f"{name}: {measure_name(m, runs[name].get('switching_share'))}" for name, m in columns
    )
    lines = [f"| w | from | distance | {header} |", "|---|---|---|" + "---|" * len(columns)]
    order = sorted(range(len(first["weights"])), key=lambda i: first["distances"][i])
    for i in order:
        w = "[" + ", ".join(f"{x:g}" for x in first["weights"][i]) + "]"
        cells = " | ".join(f"{summary[name]['measures'][m]['per_weight_mean'][i]:.3f}" for name, m in columns)
        lines.append(f"| {w} | {first['sources'][i]} | {first['distances'][i]:.3f} | {cells} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("folder", type=Path, help="the folder holding <name>/seed_<k>/transfer.json")
    parser.add_argument(
        "names",
        nargs="+",
        help="the runs' folder names (one algorithm or setting each), or LABEL=A+B to pool",
    )
    parser.add_argument("--json", type=Path, help="write the summary here")
    parser.add_argument("--table", action="store_true", help="print the summary as a Markdown table")
    args = parser.parse_args()
    entries = [entry_files(args.folder, name) for name in args.names]
    summary = {label: summary_of(files, kept) for label, files, kept in entries}
    evaluated = [entry["weights"] for entry in summary.values()]
    if any(weights != evaluated[0] for weights in evaluated):
        raise SystemExit(
            f"the runs of {', '.join(summary)} did not evaluate the same weights: summarise each set of "
            "runs that did on its own"
        )
    for name, entry in summary.items():
        for measure, values in entry["measures"].items():
            ci = values["ci"]
            shown = "" if ci is None else f" [{ci[0]:.3f}, {ci[1]:.3f}]"
            seeds = len(entry["seeds"])
            mean, worst = values["mean"], values["worst"]
            error = values.get("value_error")
            errors = "" if error is None else f"  value error {error['mean']:.3f}"
            print(f"{name:22s} {measure:24s} {mean:.3f}{shown}  worst {worst:.3f}{errors}  ({seeds} seeds)")
    if args.table:
        print(markdown_table(summary), end="")
    if args.json is not None:
        record = {
            PROVENANCE: provenance(["python", "benchmarks/transfer_seeds.py", *sys.argv[1:]]),
            **summary,
        }
        args.json.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
