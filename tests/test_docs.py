"""The repository stands on its own files: no reference to a design file or folder it does not contain."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Built from pieces so that this file does not match itself.
OUTSIDE = re.compile("|".join([r"\bDESIGN\b", "shared" + "/", "/" + "work" + "/"]))
TEXT_SUFFIXES = {".py", ".md", ".yml", ".yaml", ".toml", ".txt", ".json", ".cfg", ".ini", ""}


def _tracked_files() -> list[Path]:
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z"], cwd=ROOT, check=True, capture_output=True, text=True, timeout=60
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [ROOT / name for name in out.split("\0") if name]


def test_no_reference_to_files_outside_the_repository() -> None:
    found = []
    for path in _tracked_files():
        if path.suffix not in TEXT_SUFFIXES or not path.is_file() or path.is_symlink():
            continue
        for number, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            if OUTSIDE.search(line):
                found.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert not found, "references to files outside the repository:\n" + "\n".join(found)


def test_docs_links_point_at_files_in_the_repository() -> None:
    """Every relative link of the README and docs/ names a file that exists."""
    link = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
    broken = []
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        for target in link.findall(doc.read_text(encoding="utf-8")):
            if "://" in target:
                continue
            if not (doc.parent / target).exists():
                broken.append(f"{doc.relative_to(ROOT)}: {target}")
    assert not broken, "broken links:\n" + "\n".join(broken)


def test_code_cites_doc_sections_that_exist() -> None:
    """A comment or docstring citing ``docs/<page>.md, "<section>"`` names a heading of that page."""
    citation = re.compile(r'(docs/[\w/.-]+\.md),\s+"([^"]+)"')
    continuation = re.compile(r"\n[ \t]*(?:#:?|\*)?[ \t]*")
    wrong = []
    for path in _tracked_files():
        if path.suffix not in {".py", ".yml", ".yaml", ".toml"} or not path.is_file():
            continue
        # Comments wrap: a citation may run on over the next comment line.
        text = continuation.sub(" ", path.read_text(encoding="utf-8"))
        for page, section in citation.findall(text):
            target = ROOT / page
            lines = target.read_text(encoding="utf-8").splitlines() if target.is_file() else []
            headings = {line.lstrip("#").strip() for line in lines if line.startswith("#")}
            if section not in headings:
                wrong.append(f"{path.relative_to(ROOT)}: {page}, {section!r}")
    assert not wrong, "citations of doc sections that do not exist:\n" + "\n".join(wrong)


def test_the_python_guide_builds_the_model_cpesfa_train_would(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """docs/python.md's experiment-layer snippet runs as written (its last line, the full 45000-step run,
    replaced by a check of what it would train) and builds the zoo_configs model, not the paper's defaults."""
    from sb3_cpesfa import CPeSFASAC

    blocks = re.findall(
        r"```python\n(.*?)```", (ROOT / "docs" / "python.md").read_text(encoding="utf-8"), re.S
    )
    snippet = next(block for block in blocks if "prepare(TrainOptions" in block)
    lines = snippet.splitlines()
    assert lines[-1].startswith("result = run_experiment(TrainOptions(")
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {}
    exec("\n".join(lines[:-1]), namespace)  # the repository's own user guide
    exp: Any = namespace["exp"]
    model = exp.model
    assert isinstance(model, CPeSFASAC)
    assert (model.learning_rate, model.batch_size, model.gamma) == (3e-4, 256, 0.95)
    assert exp.steps_per_task == 5000 and len(exp.tasks) == 9
    assert not any(tmp_path.iterdir())  # "nothing written"


def _documented_names(page: str) -> set[str]:
    """The dotted names docs/api.rst documents: autodoc directives' targets and automodule members."""
    names = set(re.findall(r"^\.\. auto(?:class|function|data|exception):: ([\w.]+)", page, re.M))
    members = re.findall(r"^\.\. automodule:: ([\w.]+)\n   :members: ([^\n]+(?:\n {13}[^\n]+)*)", page, re.M)
    for module, listed in members:
        names.update(f"{module}.{name.strip()}" for name in listed.replace("\n", " ").split(","))
    return names


def _resolve(dotted: str) -> object:
    """The object a dotted name documented by autodoc names: attributes first, as autodoc reads them
    (``sb3_cpesfa.experiment.run`` is the function the package exports, not its module ``run``)."""
    import importlib

    parts = dotted.split(".")
    target: object = importlib.import_module(parts[0])
    for cut, part in enumerate(parts[1:], start=2):
        if hasattr(target, part):
            target = getattr(target, part)
        else:
            target = importlib.import_module(".".join(parts[:cut]))
    return target


def test_the_api_reference_documents_every_public_name() -> None:
    """Every name of ``sb3_cpesfa.__all__`` and of the public submodules' ``__all__`` is documented in the
    API reference, under that name or another public name of the same object."""
    import sb3_cpesfa
    import sb3_cpesfa.envs
    import sb3_cpesfa.experiment
    import sb3_cpesfa.zoo

    documented = [_resolve(name) for name in _documented_names((ROOT / "docs" / "api.rst").read_text())]
    missing = []
    for module in (sb3_cpesfa, sb3_cpesfa.envs, sb3_cpesfa.experiment):
        for name in module.__all__:
            if name != "__version__" and not any(getattr(module, name) is obj for obj in documented):
                missing.append(f"{module.__name__}.{name}")
    assert not missing, "not in docs/api.rst: " + ", ".join(missing)
    assert sb3_cpesfa.zoo.TaskSchedule in documented
