"""The env's config schema: the task's parameters as declared once in :class:`~uav_snn_rl.envs.dynamics.TaskParams`
(every field documented there), plus the two settings of an env that are not task parameters."""

from __future__ import annotations

import dataclasses
import typing
from typing import List

from uav_snn_rl.envs.dynamics import FINAL_WINDOW_SIZE, TaskParams


def _task_fields() -> list[tuple]:
    hints = typing.get_type_hints(TaskParams)
    out = []
    for f in dataclasses.fields(TaskParams):
        kind = hints[f.name]
        if typing.get_origin(kind) is tuple:  # OmegaConf keeps sequences as lists
            default = list(f.default)
            out.append((f.name, List[float], dataclasses.field(default_factory=lambda d=default: list(d))))
        else:
            out.append((f.name, kind, dataclasses.field(default=f.default)))
    return out


EnvConfig = dataclasses.make_dataclass(
    "EnvConfig",
    [
        # the final opening size w = h (the task proper; the curriculum ends here, evaluation uses it)
        ("window_size", float, dataclasses.field(default=FINAL_WINDOW_SIZE)),
        *_task_fields(),
        ("device", str, dataclasses.field(default="cpu")),  # torch device of the env
    ],
)
EnvConfig.__doc__ = "env.*: window_size, device, and every TaskParams field (uav_snn_rl/envs/dynamics.py)."
EnvConfig.__module__ = __name__
# the one-line documentation of each field (--help): TaskParams' own comments, then the two settings above
EnvConfig.__doc_sources__ = (TaskParams,)
EnvConfig.__field_docs__ = {
    "window_size": "the final opening size w = h (the curriculum ends here, evaluation uses it)",
    "device": "torch device of the env",
}
