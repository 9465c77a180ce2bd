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


# ------------------------------------------------------------------------------------------------
# docs/design.md's facts: the config groups and their keys, the sweeps, the test count, the quoted signatures
# ------------------------------------------------------------------------------------------------

DESIGN = ROOT / "docs" / "design.md"
TICKED = re.compile(r"`([^`]+)`")


def table_after(heading: str) -> list[list[str]]:
    """The cells of the first markdown table after ``heading`` (header and rule left out)."""
    lines = DESIGN.read_text().split(heading, 1)[1].splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("|"))
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]])
    return rows


def schema():
    from omegaconf import OmegaConf

    from uav_snn_rl.training.config import Config

    return OmegaConf.structured(Config)


def has_key(cfg, path: str) -> bool:
    from omegaconf import OmegaConf

    missing = object()
    return OmegaConf.select(cfg, path, default=missing) is not missing


def test_the_config_table_names_every_group_its_options_and_real_keys():
    cfg, groups, bad = schema(), set(), []
    conf_groups = {p.parent.relative_to(ROOT / "conf").as_posix() for p in (ROOT / "conf").rglob("*.yaml")} - {"."}
    for group, options, holds in table_after("## Configuration"):
        names = TICKED.findall(group)
        keys = [k.split("=", 1)[0] for k in TICKED.findall(holds)]
        dotted = [k for k in keys if "." in k and not k.endswith("*")]
        if names:
            groups.add(names[0])
            folder = ROOT / "conf" / names[0]
            assert {p.stem for p in folder.glob("*.yaml")} == set(TICKED.findall(options)), names[0]
        section = dotted[0].split(".")[0] if dotted else (names[0] if names else None)
        for key in keys:
            if key.endswith("*") or not re.fullmatch(r"\+?[\w.]+", key) or key.lstrip("+") in conf_groups:
                continue  # `train.*`, a value, a group's choice (`experiment=online`)
            path = key if "." in key or section is None or not has_key(cfg, section) else f"{section}.{key}"
            if not has_key(cfg, path):
                bad.append(path)
    assert bad == []
    assert groups == conf_groups  # every group in conf/ has its row
    assert {"task", "body"} <= {k for k in cfg} and "task" in groups


def sweep_yaml(name: str) -> dict:
    import yaml

    return yaml.safe_load((ROOT / "conf" / "sweep" / f"{name}.yaml").read_text())


def test_the_sweeps_table_is_conf_sweep():
    rows = table_after("### Sweeps")
    assert {TICKED.findall(r[0])[0] for r in rows} == {p.stem for p in (ROOT / "conf" / "sweep").glob("*.yaml")}
    for name_cell, preset, swept, jobs in rows:
        name = TICKED.findall(name_cell)[0]
        doc = sweep_yaml(name)
        params = {k: str(v).split(",") for k, v in doc["hydra"]["sweeper"]["params"].items()}
        documented = dict(t.split("=", 1) for t in TICKED.findall(swept))
        assert {k: v.split(",") for k, v in documented.items()} == params, name
        experiment = next(
            (d["override /experiment"] for d in doc["defaults"] if isinstance(d, dict) and "override /experiment" in d),
            "paper",
        )
        assert TICKED.findall(preset) == [f"experiment={experiment}"], name
        count = 1
        for values in params.values():
            count *= len(values)
        assert int(jobs) == count, name


def test_the_test_count_design_states_is_about_right():
    text = DESIGN.read_text().split("## Tests", 1)[1]
    functions, files = (int(v) for v in re.search(r"about (\d+) test functions in (\d+) files", text).groups())
    tests = sorted((ROOT / "tests").glob("test_*.py"))
    count = sum(len(re.findall(r"^(?:async )?def test_", p.read_text(), re.M)) for p in tests)
    assert abs(count - functions) <= 0.2 * functions and abs(len(tests) - files) <= 0.2 * files, (count, len(tests))


SIGNATURE_HOMES = ("uav_snn_rl", "uav_snn_rl.envs", "uav_snn_rl.models", "uav_snn_rl.policy", "uav_snn_rl.export")


def quoted_callable(name: str):
    """The package's public function or class a quoted ``name(...)`` means (None: not the package's)."""
    import importlib
    import inspect

    if "." in name:
        module, attr = name.rsplit(".", 1)
        homes = (module,) if module.startswith("uav_snn_rl") else ()
    else:
        homes, attr = SIGNATURE_HOMES, name
    for home in homes:
        obj = getattr(importlib.import_module(home), attr, None)
        if inspect.isfunction(obj) or inspect.isclass(obj):
            return obj
    return None


def parameters_of(obj) -> list:
    import inspect

    params = list(inspect.signature(obj.__init__ if inspect.isclass(obj) else obj).parameters.values())
    return params[1:] if inspect.isclass(obj) else params


def test_the_signatures_design_quotes_are_the_code():
    """A quote with ``**`` or three or more arguments is a signature: every parameter in order, with its default
    where it gives one. A shorter quote is a call: it must bind (its keywords are parameters)."""
    import ast
    import inspect

    checked, bad = [], []
    for name, args in re.findall(r"`([\w.]+)\(([^`]*)\)`", DESIGN.read_text()):
        obj = quoted_callable(name)
        if obj is None:
            continue
        call = ast.parse(f"f({args})", mode="eval").body
        params = parameters_of(obj)
        if any(k.arg is None for k in call.keywords) or len(call.args) + len(call.keywords) >= 3:
            quoted = [a.id for a in call.args] + [k.arg or k.value.id for k in call.keywords]
            if quoted != [p.name for p in params]:
                bad.append(f"{name}({args}): the code has {[p.name for p in params]}")
            for k in call.keywords:
                real = next((p.default for p in params if p.name == k.arg), None)
                if k.arg is not None and ast.literal_eval(k.value) != real:
                    bad.append(f"{name}: {k.arg}={ast.unparse(k.value)}, the code's default is {real!r}")
        else:
            sig = inspect.Signature(params)
            try:
                sig.bind_partial(*call.args, **{k.arg: k.value for k in call.keywords})
            except TypeError as err:
                bad.append(f"{name}({args}): {err}")
        checked.append(name.rsplit(".", 1)[-1])
    assert bad == []
    assert {"make_env", "make_actor", "UAVWindowEnv"} <= set(checked)
