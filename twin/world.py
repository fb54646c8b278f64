"""Simulation options for packed objects and a minimal floor world, on ``mujoco.MjSpec``.

:func:`apply_physics_options` sets the integrator, friction cones and solver that the contact
parameters of :class:`twin.bodies.BodyParams` were tuned for; :func:`floor_scene` is an empty
world with a floor under those options, for settling objects on their own.
"""

from __future__ import annotations

import math

import mujoco

from planner.errors import InvalidInputError

GRAVITY = (0.0, 0.0, -9.81)
"""Gravity in [m/s^2]."""


def apply_physics_options(spec: mujoco.MjSpec, timestep: float = 0.002) -> None:
    """Sets the simulation options the object parameters were tuned for.

    Implicit-fast integration (stable with the stiff contacts of ``BodyParams``), elliptic
    friction cones with ``impratio`` 10 (less tangential creep of resting objects than
    pyramidal cones), gravity -9.81 m/s^2 and the Newton solver.

    Args:
        spec: spec to modify in place.
        timestep: integration step in [s].

    Raises:
        InvalidInputError: for a non-positive or non-finite timestep.
    """
    if not isinstance(timestep, (int, float)) or not (math.isfinite(timestep) and timestep > 0):
        raise InvalidInputError(f"timestep must be a positive number of seconds, got {timestep!r}")
    opt = spec.option
    opt.timestep = float(timestep)
    opt.gravity = list(GRAVITY)
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = 10.0
    opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    opt.iterations = 100
    opt.ls_iterations = 50


def floor_scene(timestep: float = 0.002, floor_friction: tuple[float, float, float] = (
        0.8, 0.02, 0.001)) -> mujoco.MjSpec:
    """A minimal world: an infinite plane floor at z = 0 under gravity.

    Args:
        timestep: integration step in [s].
        floor_friction: (sliding [-], torsional [m], rolling [m]) friction of the floor.

    Returns:
        A new spec with ``apply_physics_options`` applied and a floor geom named ``"floor"``.
    """
    spec = mujoco.MjSpec()
    spec.modelname = "floor_scene"
    apply_physics_options(spec, timestep)
    spec.worldbody.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 0.05],
        friction=list(floor_friction), rgba=[0.8, 0.8, 0.8, 1.0], condim=4,
    )
    spec.worldbody.add_light(name="sun", pos=[0.0, 0.0, 2.0], dir=[0.0, 0.0, -1.0],
                             type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    return spec
