"""docs/design.md matches the tree: its "What is where" names every module of the package and every tool in the
entry of the folder it lives in, and names no file that is not there."""

import re
from pathlib import Path

from tests.conftest import ROOT

PACKAGE = ROOT / "uav_snn_rl"
DIR_ENTRY = re.compile(r"^  (\w+)/\s")  # "  envs/   dynamics.py (...)": a folder of the package
TOP_ENTRY = re.compile(r"^(\w+)/\s")  # "tools/   bench.py ...": a folder of the repository


def where_entries() -> dict[Path, str]:
    """The folder each entry of the "What is where" block describes, and the entry's text."""
    text = (ROOT / "docs" / "design.md").read_text()
    block = text.split("## What is where", 1)[1].split("```", 2)[1]
    entries: dict[Path, str] = {}
    current = None
    for line in block.splitlines()[1:]:
        if m := DIR_ENTRY.match(line):
            current = PACKAGE / m.group(1)
        elif m := TOP_ENTRY.match(line):
            current = ROOT / m.group(1)
        elif line.startswith("  ") and not line.startswith("   "):
            current = PACKAGE  # "  policy.py (...), checkpoint.py ...": the package's own modules
        if current is not None:
            entries[current] = entries.get(current, "") + " " + line
    return entries


def modules() -> list[Path]:
    files = [*PACKAGE.rglob("*.py"), *(ROOT / "tools").glob("*.py")]
    return sorted(p for p in files if p.name != "__init__.py" or p.parent.name == "native")


def entry_of(path: Path, entries: dict[Path, str]) -> Path:
    folder = path.parent
    while folder not in entries and folder != ROOT:
        folder = folder.parent
    return folder


def test_every_module_and_tool_is_named_where_it_lives():
    entries = where_entries()
    unnamed = [
        str(p.relative_to(ROOT))
        for p in modules()
        if not re.search(rf"(?<![\w/]){re.escape(p.name)}\b", entries.get(entry_of(p, entries), ""))
    ]
    assert unnamed == []


def test_every_file_design_names_exists():
    missing = []
    for path, text in where_entries().items():
        present = {p.name for p in (path.glob("*.py") if path == PACKAGE else path.rglob("*.py"))}
        missing += [f"{path.name}/{n}" for n in sorted(set(re.findall(r"(?<![\w/.])(\w+\.py)\b", text)) - present)]
    assert missing == []


def test_the_run_directory_readers_design_names_exist():
    import uav_snn_rl.runfiles as runfiles

    text = where_entries()[PACKAGE]
    readers = re.findall(r"\b((?:read|run)_\w+)", text)
    assert readers and [r for r in readers if not hasattr(runfiles, r)] == []
