"""The bodies of the one env, by name (``body=``): the paper's point mass, the Crazyflie-class quadrotor and the
inspection-class x500 (issue 28). Adding an airframe of a known kind (as the x500) is
one entry in :data:`BODIES`; a new kind of body is its module (the interface of
:class:`~uav_snn_rl.envs.dynamics.PointMass`), its entry in :data:`BODIES` and its reference controller's in
:data:`REFERENCES` (docs/design.md, "Adding a body").

Its own module so that the layers stay acyclic: ``dynamics`` (the point mass, the task's rules) <- ``quadrotor``
<- ``bodies``; everything that picks a body by name imports this.
"""

from __future__ import annotations

from uav_snn_rl.envs.dynamics import POINT_MASS, PointMass, TaskParams
from uav_snn_rl.envs.quadrotor import QUADROTOR, X500, Quadrotor
from uav_snn_rl.envs.references import point_mass_reference, quadrotor_reference
from uav_snn_rl.envs.refusals import refuse

BODIES = {POINT_MASS.name: POINT_MASS, QUADROTOR.name: QUADROTOR, X500.name: X500}
DEFAULT_BODY = POINT_MASS.name  # the paper's
REFERENCES = {PointMass: point_mass_reference, Quadrotor: quadrotor_reference}  # each kind's reference controller


def reference_controller(env):
    """The privileged upper reference of ``env``'s body on its track (env-scale actions from the raw state)."""
    return REFERENCES[type(env.body)](env)


def body_of(name):
    """The body called ``name`` (or a body object of a known kind, e.g. a quadrotor with other parameters);
    anything else is refused in one line."""
    if not isinstance(name, str) and getattr(name, "name", None) in BODIES:
        return name
    if name not in BODIES:
        refuse("body", name, f"one of {', '.join(BODIES)}")
    return BODIES[name]


def action_bound_of(body, params: TaskParams) -> float:
    """The bound of the body's action (the env clips to it, the tanh scaling reaches it): ``env.action_bound``
    for the point mass's acceleration, the quadrotor's own 1 for its normalised command."""
    return float(body_of(body).action_bound(params))
