"""Names that read: the library imports no module under a one-letter alias (``dynamics``, not ``D``)."""

import ast

from tests.test_architecture import all_modules


def one_letter_aliases(source: str) -> list[str]:
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found += [f"{a.name} as {a.asname}" for a in node.names if a.asname and len(a.asname.lstrip("_")) == 1]
    return found


def test_no_module_is_imported_under_a_one_letter_alias():
    offenders = [
        f"{name}: {alias}" for name, path in all_modules().items() for alias in one_letter_aliases(path.read_text())
    ]
    assert offenders == []


def test_the_alias_check_sees_one():
    assert one_letter_aliases("from uav_snn_rl.envs import dynamics as D\nimport numpy as np\n") == ["dynamics as D"]
