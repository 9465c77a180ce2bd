"""Keys the schema does not know: Hydra's ``+key=value`` adds them to a structured config without a word (its
own hint for a mistyped key says to add ``+``), and the trainer never reads them. :func:`unknown_keys` finds
them against the schema, :func:`check_known_keys` refuses them in one line with the nearest known key."""

from __future__ import annotations

import difflib

from omegaconf import DictConfig, OmegaConf


def unknown_keys(cfg: DictConfig, schema: DictConfig, prefix: str = "") -> list[tuple[str, list[str]]]:
    """``(dotted key, the known keys beside it)`` for every key of ``cfg`` that ``schema`` lacks; free-form
    nodes (plain dicts, ``Any``) take any key."""
    out = []
    for key in cfg.keys():
        path = f"{prefix}{key}"
        if path == "hydra":  # Hydra's own node, where a composition returns it
            continue
        if key not in schema:
            out.append((path, [str(k) for k in schema.keys()]))
            continue
        node, ref = cfg._get_node(key), schema._get_node(key)
        if isinstance(node, DictConfig) and isinstance(ref, DictConfig) and OmegaConf.get_type(ref) not in (dict, None):
            out += unknown_keys(node, ref, path + ".")
    return out


def check_known_keys(cfg: DictConfig, schema_class, error=ValueError) -> None:
    """Refuse the first key the schema (``schema_class``, a dataclass) does not know, in one line."""
    found = unknown_keys(cfg, OmegaConf.structured(schema_class))
    if not found:
        return
    key, siblings = found[0]
    parent, _, leaf = key.rpartition(".")
    near = difflib.get_close_matches(leaf, siblings, n=1)
    hint = f"; did you mean {'.'.join(filter(None, (parent, near[0])))}?" if near else ""
    raise error(f"{key} is not a config key (a + override adds keys nothing reads){hint}")
