"""``--help`` of the Hydra commands: the groups a command reads, then every setting with its value and the
one-line documentation its schema field carries (the comment beside the field in the dataclass).

Hydra's own help lists every group of the shared config folder (``uav-snn-eval`` would offer ``model`` and
``experiment``, which it refuses) and values without a word on them. ``conf/config.yaml`` and ``conf/eval.yaml``
set ``hydra.help.template`` to ``${uav_help:COMMAND}``; the resolver below writes it from the composed config
(``_root_``), so the values shown are those of the overrides given with ``--help``.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import json
import re
from pathlib import Path

from omegaconf import DictConfig, ListConfig, OmegaConf

RESOLVER = "uav_help"
# the config groups each command reads (None: every group of conf/, so a new group shows without an edit here)
GROUPS: dict[str, tuple[str, ...] | None] = {"train": None, "eval": ("task",)}
USAGE = {
    "train": "uav-snn-train [group=option ...] [key=value ...]   (-m: a sweep, e.g. -m +sweep=default)",
    "eval": "uav-snn-eval checkpoint=PATH [key=value ...]   (or policy=pd|random, or policy=nir nir=GRAPH.nir)",
}
SCHEMAS: dict[str, type] = {}  # command -> its config's schema dataclass (filled by register)
_FIELD = re.compile(r"^\s+(\w+)\s*:[^#]*#\s*(.+?)\s*$")


@functools.cache
def field_docs(cls) -> dict[str, str]:
    """``{field: its one-line comment}`` of a dataclass, read from its source (empty when it has none)."""
    try:
        lines = inspect.getsource(cls).splitlines()
    except (OSError, TypeError):  # no source of its own (made by make_dataclass): its __doc_sources__
        lines = []
    names = {f.name for f in dataclasses.fields(cls)}
    docs = {m[1]: m[2] for m in map(_FIELD.match, lines) if m and m[1] in names}
    for source in getattr(cls, "__doc_sources__", ()):  # a schema made from another class (EnvConfig)
        docs.update({k: v for k, v in field_docs(source).items() if k in names})
    return {**docs, **getattr(cls, "__field_docs__", {})}


def _value(node) -> str:
    raw = OmegaConf.to_container(node, resolve=False) if isinstance(node, (DictConfig, ListConfig)) else node
    return "null" if raw is None else json.dumps(raw) if isinstance(raw, (list, dict, bool)) else str(raw)


def _section_type(cls, key: str):
    """The dataclass of field ``key`` of ``cls`` when that field is a section (a nested dataclass), else None."""
    if not dataclasses.is_dataclass(cls):
        return None
    f = next((f for f in dataclasses.fields(cls) if f.name == key), None)
    if f is None or f.default_factory is dataclasses.MISSING:
        return None
    return f.default_factory if dataclasses.is_dataclass(f.default_factory) else None


def setting_lines(node: DictConfig, cls, prefix: str = "", skip=("hydra",)) -> list[str]:
    """``key=value  # doc`` for every leaf of ``node`` (composed from the schema dataclass ``cls``), a section's
    keys by their dotted path; the value as given (an interpolation unresolved)."""
    docs = field_docs(cls) if dataclasses.is_dataclass(cls) else {}
    out = []
    for key in node.keys():
        if key in skip:
            continue
        child, section = node._get_node(key), _section_type(cls, key)
        if isinstance(child, DictConfig) and section is not None:
            out += setting_lines(child, section, f"{prefix}{key}.", ())
            continue
        value = _value(child if isinstance(child, (DictConfig, ListConfig)) else child._value())
        doc = docs.get(key, "")
        out.append(f"  {prefix}{key}={value}" + (f"  # {doc}" if doc else ""))
    return out


def _groups(command: str) -> dict[str, str]:
    """``{group: its options}`` a command reads, from the folders of conf/ (Hydra's own ``hydra/`` aside)."""
    from uav_snn_rl.conf import CONF_DIR

    folders = sorted(p for p in Path(CONF_DIR).iterdir() if p.is_dir() and p.name not in ("hydra", "__pycache__"))
    wanted = GROUPS[command]
    return {
        p.name: ", ".join(sorted(f.stem for f in p.glob("*.yaml")))
        for p in folders
        if wanted is None or p.name in wanted
    }


def help_text(command: str, _root_: DictConfig) -> str:
    """The help of ``command`` for the composed config ``_root_`` (a Hydra template: ``$`` doubled)."""
    if command not in SCHEMAS:
        raise ValueError(f"{RESOLVER}: unknown command {command!r}; known: {', '.join(SCHEMAS)}")
    lines = [f"usage: {USAGE[command]}", "", "== Config groups (group=option) =="]
    lines += [f"  {group}: {options}" for group, options in _groups(command).items()]
    lines += ["", "== Settings (key=value as composed now  # what it is) =="]
    lines += setting_lines(_root_, SCHEMAS[command])
    lines += ["", "Hydra's own flags: --hydra-help; the composed config alone: --cfg job"]
    return "\n".join(lines).replace("$", "$$")


def register(command: str, schema) -> None:
    """Make ``${uav_help:COMMAND}`` resolvable for ``command``, whose config is composed from the dataclass
    ``schema`` (the command modules call it at import; the schema's module stays theirs)."""
    SCHEMAS[command] = schema
    if not OmegaConf.has_resolver(RESOLVER):
        OmegaConf.register_new_resolver(RESOLVER, help_text)
