"""Settle checks: drop one object on a floor and measure how far it moves, plus warning reads.

``drop_on_floor`` is the physical sanity check of an object model (hulls, mass, centre of mass,
contact parameters): an object released in its upright rest pose just above a flat floor must
come to rest where it was put, upright. ``check_warnings`` turns MuJoCo's warning counters into
messages, so scene tests can fail on any warning as Menagerie's model tests do.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from planner.errors import InvalidInputError
from planner.meshgen import TriangleMesh
from twin.bodies import DEFAULT_BODY_PARAMS, BodyParams, add_object_body
from twin.world import floor_scene

SETTLE_WINDOW = 0.2
"""Time in [s] the object must stay below the speed tolerance to count as settled."""

_QUARTERS = 4

_WARNING_TEXT = {
    mujoco.mjtWarning.mjWARN_INERTIA: "bad inertia (body mass or inertia too small)",
    mujoco.mjtWarning.mjWARN_CONTACTFULL: "contact buffer full (too many contacts)",
    mujoco.mjtWarning.mjWARN_CNSTRFULL: "constraint buffer full",
    mujoco.mjtWarning.mjWARN_BADQPOS: "bad qpos (NaN or huge): simulation reset",
    mujoco.mjtWarning.mjWARN_BADQVEL: "bad qvel (NaN or huge): simulation reset",
    mujoco.mjtWarning.mjWARN_BADQACC: "bad qacc (NaN or huge): simulation unstable, reset",
    mujoco.mjtWarning.mjWARN_BADCTRL: "bad ctrl (NaN or huge)",
}


@dataclass(frozen=True)
class SettleResult:
    """Outcome of ``drop_on_floor``.

    Attributes:
        position_drift: distance in [m] between the final body origin and where it would rest
            undisturbed (same x, y; lowest point at z = 0).
        tilt: angle in [rad] between the body's z axis and the world z axis at the end.
        settled: True if, averaged over the last ``SETTLE_WINDOW`` and over each quarter of
            it, no hull point moved faster than the speed tolerance (pose change divided by
            the duration).
        time: simulated time in [s] until settled (or the time limit).
        max_speed: largest instantaneous point-speed bound ``|v| + |w| r`` over the last
            ``SETTLE_WINDOW`` in [m/s] (r: farthest hull vertex from the body origin). Resting
            objects whose base has many coplanar vertices (chamfered boxes, prisms) chatter in
            MuJoCo's plane-convex contact at ~1e-2 rad/s with sub-micron amplitude, so this can
            exceed the tolerance while the object does not move.
    """

    position_drift: float
    tilt: float
    settled: bool
    time: float
    max_speed: float


def clear_warnings(data: mujoco.MjData) -> None:
    """Zeroes MuJoCo's warning counters in ``data``, so that :func:`check_warnings` reports
    only what happens from now on."""
    for warning in data.warning:
        warning.number = 0


def check_warnings(model: mujoco.MjModel, data: mujoco.MjData) -> list[str]:
    """Messages for every MuJoCo warning raised so far in ``data``.

    Args:
        model: the model (kept for symmetry with MuJoCo calls and model naming).
        data: the simulation state whose ``warning`` counters are read.

    Returns:
        One message per warning type with a non-zero count, empty if all is well.
    """
    del model  # the counters live in data; the model is accepted for a uniform call signature
    messages = []
    for warning in mujoco.mjtWarning.__members__.values():
        if warning == mujoco.mjtWarning.mjNWARNING:
            continue
        stat = data.warning[int(warning)]
        if stat.number > 0:
            text = _WARNING_TEXT.get(warning, warning.name)
            messages.append(f"{warning.name}: {text}; {stat.number} time(s), "
                            f"last info {stat.lastinfo}")
    return messages


def _mean_speed(start: tuple[np.ndarray, np.ndarray], end: tuple[np.ndarray, np.ndarray],
                radius: float, duration: float) -> float:
    """Mean point-speed bound in [m/s] between two poses (position [m], quaternion wxyz).

    ``(|dp| + angle(dq) r) / duration``: no point within ``radius`` of the body origin moved
    faster on average.
    """
    dot = min(1.0, abs(float(np.dot(start[1], end[1]))))
    angle = 2.0 * math.acos(dot)
    return (float(np.linalg.norm(end[0] - start[0])) + angle * radius) / duration


def _calm(history: deque[tuple[np.ndarray, np.ndarray]], radius: float, duration: float,
          speed_tol: float) -> bool:
    """True if the mean point speed over the window and over each of its quarters is below
    ``speed_tol`` [m/s] (quarters catch an oscillation that returns to its start pose)."""
    n = len(history) - 1
    marks = [round(k * n / _QUARTERS) for k in range(_QUARTERS + 1)]
    spans = [(0, n), *itertools.pairwise(marks)]
    return all(
        _mean_speed(history[a], history[b], radius, duration * (b - a) / n) < speed_tol
        for a, b in spans
    )


def _positive(value: float, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
        math.isfinite(value) and value > 0
    ):
        raise InvalidInputError(f"{what} must be a positive finite number, got {value!r}")
    return float(value)


def drop_on_floor(
    hulls: Sequence[TriangleMesh],
    mass: float,
    com: np.ndarray | None = None,
    drop_height: float = 0.005,
    max_time: float = 3.0,
    speed_tol: float = 1e-3,
    params: BodyParams = DEFAULT_BODY_PARAMS,
    quat: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
    timestep: float = 0.002,
) -> SettleResult:
    """Releases an object above a floor and simulates until it rests.

    The object starts with orientation ``quat`` (identity: its upright modelling pose) and its
    lowest hull point ``drop_height`` above the floor, centred at x = y = 0. The simulation
    stops once the window-averaged point speed (see ``SettleResult.settled``) over the last
    ``SETTLE_WINDOW`` is below ``speed_tol``, or at ``max_time``.

    Args:
        hulls: convex collision pieces in the object frame [m].
        mass: total mass in [kg].
        com: centre of mass in the object frame [m], or None for the hull centroid.
        drop_height: initial gap between the lowest point and the floor in [m] (>= 0).
        max_time: simulated time limit in [s].
        speed_tol: point-speed bound in [m/s] below which the object counts as resting.
        params: contact parameters of the object.
        quat: initial orientation (w, x, y, z); the reference rest pose is always upright.
        timestep: integration step in [s].

    Returns:
        Drift and tilt relative to the upright rest pose, with settle time and speed.

    Raises:
        InvalidInputError: for bad arguments (see also ``add_object_body``).
    """
    max_time = _positive(max_time, "max_time")
    speed_tol = _positive(speed_tol, "speed_tol")
    if isinstance(drop_height, bool) or not isinstance(drop_height, (int, float)) or not (
        math.isfinite(drop_height) and drop_height >= 0
    ):
        raise InvalidInputError(f"drop_height must be a finite number >= 0, got {drop_height!r}")
    hulls = list(hulls)
    if not hulls:
        raise InvalidInputError("object 'probe': needs at least one collision hull")
    verts = np.concatenate([np.asarray(h.vertices, dtype=np.float64) for h in hulls])
    q = np.asarray(quat, dtype=np.float64)
    rot = np.zeros(9)
    if q.shape != (4,) or not np.isfinite(q).all() or np.linalg.norm(q) < 1e-9:
        raise InvalidInputError(f"quat must be 4 finite numbers, not all zero, got {quat!r}")
    mujoco.mju_quat2Mat(rot, q / np.linalg.norm(q))
    z_low = float((verts @ rot.reshape(3, 3).T)[:, 2].min())
    rest_z = -float(verts[:, 2].min())  # origin height of the undisturbed upright rest pose
    radius = float(np.linalg.norm(verts, axis=1).max())

    spec = floor_scene(timestep)
    add_object_body(spec, "probe", hulls, mass, com, [0.0, 0.0, drop_height - z_low], q,
                    params=params)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    body = model.body("probe").id
    vel = np.zeros(6)
    window = max(1, round(SETTLE_WINDOW / model.opt.timestep))
    history: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=window + 1)
    speeds: deque[float] = deque(maxlen=window)
    settled = False
    while data.time < max_time:
        mujoco.mj_step(model, data)
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, body, vel, 0)
        speeds.append(float(np.linalg.norm(vel[3:]) + np.linalg.norm(vel[:3]) * radius))
        history.append((data.xpos[body].copy(), data.xquat[body].copy()))
        if len(history) > window and _calm(history, radius, window * model.opt.timestep,
                                           speed_tol):
            settled = True
            break
    pos = data.xpos[body]
    drift = float(np.linalg.norm(pos - np.array([0.0, 0.0, rest_z])))
    z_axis_z = float(np.clip(data.xmat[body].reshape(3, 3)[2, 2], -1.0, 1.0))
    return SettleResult(position_drift=drift, tilt=math.acos(z_axis_z), settled=settled,
                        time=float(data.time), max_speed=max(speeds))
