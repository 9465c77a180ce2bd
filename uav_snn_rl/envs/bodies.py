"""The bodies of the one env, by name (``body=``): the paper's point mass, the Crazyflie-class quadrotor and the
inspection-class x500 (issue 28). Adding a body is its module (the interface of
:class:`~uav_snn_rl.envs.dynamics.PointMass`) and one entry in :data:`BODIES`.

Its own module so that the layers stay acyclic: ``dynamics`` (the point mass, the task's rules) <- ``quadrotor``
<- ``bodies``; everything that picks a body by name imports this.
"""

from __future__ import annotations

from uav_snn_rl.envs.dynamics import POINT_MASS, TaskParams
from uav_snn_rl.envs.quadrotor import QUADROTOR, X500

BODIES = {POINT_MASS.name: POINT_MASS, QUADROTOR.name: QUADROTOR, X500.name: X500}
DEFAULT_BODY = POINT_MASS.name  # the paper's


def body_of(name):
    """The body called ``name`` (or a body object of a known kind, e.g. a quadrotor with other parameters);
    anything else is refused in one line."""
    if not isinstance(name, str) and getattr(name, "name", None) in BODIES:
        return name
    if name not in BODIES:
        raise ValueError(f"body={name!r} is invalid: must be one of {', '.join(BODIES)}")
    return BODIES[name]


def action_bound_of(body, params: TaskParams) -> float:
    """The bound of the body's action (the env clips to it, the tanh scaling reaches it): ``env.action_bound``
    for the point mass's acceleration, the quadrotor's own 1 for its normalised command."""
    return float(body_of(body).action_bound(params))
