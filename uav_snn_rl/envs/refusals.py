"""The one wording of a refused value: ``KEY=VALUE is invalid: must be RULE`` (one line, naming the key).

Its own module, importing nothing, so that every layer can word a refusal the same way: the task's parameters,
the levels, the env's spec, the training config, the evaluation and export options.
"""

from __future__ import annotations


def refuse(key: str, value, rule: str, error: type[Exception] = ValueError):
    """Raise ``error("KEY=VALUE is invalid: must be RULE")``; ``error`` is a ValueError (or a subclass of it,
    e.g. the training config's ConfigError)."""
    raise error(f"{key}={value!r} is invalid: must be {rule}")


def require(ok: bool, key: str, value, rule: str, error: type[Exception] = ValueError) -> None:
    """:func:`refuse` unless ``ok``."""
    if not ok:
        refuse(key, value, rule, error)
