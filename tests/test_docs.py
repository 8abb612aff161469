"""The documentation follows the tree: every module is named in docs/architecture.md, and no document or
docstring points at a file that is not in the repository."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "sctqp"
ARCHITECTURE = ROOT / "docs" / "architecture.md"
DECISIONS = ROOT / "docs" / "decisions"
# a source file name, optionally with folders: "docs/architecture.md", "qp.py", "scene.xml" (data names
# such as "trials.csv" are usually outputs a command writes, not files of the repository)
FILE_REFERENCE = re.compile(r"(?<![\w./-])((?:[\w-]+/)*[\w-]+\.(?:md|py|xml|toml))(?![\w/])")


def _modules() -> list[str]:
    return sorted(
        str(path.relative_to(PACKAGE)) for path in PACKAGE.rglob("*.py") if path.name != "__init__.py"
    )


def test_architecture_names_every_module() -> None:
    text = ARCHITECTURE.read_text(encoding="utf-8")
    missing = [module for module in _modules() if module not in text]
    assert not missing, f"docs/architecture.md does not name: {missing}"


def test_architecture_names_no_module_that_does_not_exist() -> None:
    text = ARCHITECTURE.read_text(encoding="utf-8")
    named = set(re.findall(r"\b((?:[a-z_]+/)*[a-z_]+\.py)\b", text))
    modules = set(_modules())
    existing = {path for path in PATHS if path.endswith(".py")}
    stale = sorted(
        name
        for name in named
        if name not in modules
        and name not in existing
        and not any(module.endswith("/" + name) or module == name for module in modules)
        and not any(path.endswith(name) for path in existing)
    )
    assert not stale, f"docs/architecture.md names modules that do not exist: {stale}"


SKIPPED_FOLDERS = {".venv", ".git", "out", "__pycache__", ".pytest_cache", ".ruff_cache", "node_modules"}


def _repository_paths() -> set[str]:
    """Every file and folder of the working tree, relative to the root (build outputs and caches skipped)."""
    paths: set[str] = set()
    for folder, subfolders, names in os.walk(ROOT):
        subfolders[:] = [name for name in subfolders if name not in SKIPPED_FOLDERS]
        relative = Path(folder).relative_to(ROOT)
        for name in [*subfolders, *names]:
            paths.add(str(relative / name))
    return paths


PATHS = _repository_paths()
NAMES = {path.rsplit("/", 1)[-1] for path in PATHS}


def _documents() -> list[Path]:
    sources = list(PACKAGE.rglob("*.py")) + list((ROOT / "docs").glob("*.md"))
    sources += list(DECISIONS.glob("*.md"))
    sources += [ROOT / "README.md", ROOT / "BENCHMARKS.md"]
    return [path for path in sources if path.exists()]


@pytest.mark.parametrize("document", _documents(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_reference_to_a_missing_file(document: Path) -> None:
    text = document.read_text(encoding="utf-8")
    missing = []
    for reference in set(FILE_REFERENCE.findall(text)):
        name = reference.rsplit("/", 1)[-1]
        if reference in PATHS or any(path.endswith("/" + reference) for path in PATHS):
            continue
        if "/" not in reference and name in NAMES:
            continue
        if name.startswith(("my_", "your_", "junk", "demos.", "skill.", "page.", "template.")):
            continue  # placeholders in usage examples
        missing.append(reference)
    assert not missing, f"{document.relative_to(ROOT)} refers to files not in the repository: {missing}"


# a decision record, named with or without its folder: "docs/decisions/0018-tick-qp-settings.md" or
# "0018-tick-qp-settings.md"
DECISION_REFERENCE = re.compile(r"(?<![\w-])(\d{4}-[a-z0-9]+(?:-[a-z0-9]+)*\.md)\b")
DECISION_FILE = re.compile(r"\d{4}-[a-z0-9]+(?:-[a-z0-9]+)*\.md")
TEXT_SUFFIXES = {".py", ".md", ".toml", ".txt", ".cfg", ".yml", ".yaml"}


def _decision_files() -> list[Path]:
    return sorted(path for path in DECISIONS.glob("*.md") if path.name != "README.md")


def _text_files() -> list[Path]:
    files = []
    for path in PATHS:
        full = ROOT / path
        if full.suffix in TEXT_SUFFIXES and full.is_file():
            files.append(full)
    return sorted(files)


def test_every_named_decision_exists() -> None:
    existing = {path.name for path in _decision_files()}
    missing = sorted(
        f"{path.relative_to(ROOT)}: {name}"
        for path in _text_files()
        for name in set(DECISION_REFERENCE.findall(path.read_text(encoding="utf-8", errors="replace")))
        if name not in existing
    )
    assert not missing, f"decision records named but not in docs/decisions/: {missing}"


def test_the_decision_index_lists_every_decision() -> None:
    index = (DECISIONS / "README.md").read_text(encoding="utf-8")
    files = _decision_files()
    assert files, "docs/decisions/ holds no decision record"
    unlisted = [path.name for path in files if f"]({path.name})" not in index]
    assert not unlisted, f"docs/decisions/README.md does not list: {unlisted}"


@pytest.mark.parametrize("record", _decision_files(), ids=lambda p: p.name)
def test_a_decision_record_has_its_number_title_and_date(record: Path) -> None:
    assert DECISION_FILE.fullmatch(record.name), f"{record.name}: not NNNN-short-slug.md"
    lines = record.read_text(encoding="utf-8").splitlines()
    assert lines[0].startswith(f"# {record.name[:4]}. "), f"{record.name}: the title must read '# NNNN. ...'"
    assert any(re.match(r"Date: \d{4}-\d{2}-\d{2}\b", line) for line in lines[:5]), f"{record.name}: no date"


def _module_imports() -> dict[str, set[str]]:
    """sctqp's modules and the sctqp modules each imports (lazy imports inside functions included,
    ``TYPE_CHECKING`` blocks not: they never run), read from the source by grimp."""
    import grimp

    graph = grimp.build_graph("sctqp", cache_dir=None, exclude_type_checking_imports=True)
    return {module: set(graph.find_modules_directly_imported_by(module)) for module in graph.modules}


def test_no_import_circle_between_modules() -> None:
    import graphlib

    imports = _module_imports()
    # a package's __init__ re-exporting its own submodules is not a circle: drop package -> own child edges
    edges = {
        module: {target for target in targets if not target.startswith(module + ".")}
        for module, targets in imports.items()
    }
    try:
        tuple(graphlib.TopologicalSorter(edges).static_order())
    except graphlib.CycleError as error:
        pytest.fail(f"import circle: {' -> '.join(error.args[1])}")


def test_no_module_imports_a_private_name_or_module_of_another_package() -> None:
    imports = _module_imports()
    crossing = []
    for module, targets in imports.items():
        home = module.split(".")[:2]
        for target in targets:
            private = any(
                part.startswith("_") and not part.startswith("__") for part in target.split(".")[2:]
            )
            if private and target.split(".")[:2] != home:
                crossing.append(f"{module} -> {target}")
    assert not crossing, crossing
