"""Free rigid bodies for packed objects, built with ``mujoco.MjSpec``.

An object enters the twin as a list of convex hulls (from a convex decomposition, or the
object's own convex hull when it is convex enough) plus an optional visual mesh. Each hull
becomes one mesh asset and one collision geom (Menagerie ``collision`` style: group 3,
``contype = conaffinity = 1``); the visual mesh becomes a geom in group 2 that never collides
and carries no mass. The body's mass and inertia are set explicitly from the hulls (uniform
density over the hull volumes, :mod:`twin.hull_mass`), so

* the compiled ``model.body_mass`` equals the requested mass exactly,
* the centre of mass can be moved to a measured or assumed point (``com``),
* thin or flat hulls never trip MuJoCo's "mesh volume is too small" check: every mesh asset is
  compiled with shell inertia, which MuJoCo only uses to place the geom frame.

All names are prefixed with the object name (``"<name>/hull3"``, ``"<name>/visual"``) so many
objects, even with identical hulls, coexist in one spec. The simulation options the contact
parameters were tuned for are set by :mod:`twin.world`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from planner.errors import InvalidInputError
from planner.meshgen import TriangleMesh
from twin.hull_mass import hull_mass_properties


@dataclass(frozen=True)
class BodyParams:
    """Contact parameters of an object's collision geoms.

    MuJoCo combines two geoms' friction with the element-wise maximum and their ``solref`` /
    ``solimp`` by ``solmix`` weighting (equal here), so these values govern object-object and
    object-floor contacts alike as long as the floor is not stickier.

    Attributes:
        friction: (sliding [-], torsional [m], rolling [m]) coefficients. Sliding 0.8 is at the
            grippy end of cardboard or plastic on plastic (measured 0.4-0.8); MuJoCo's soft
            contacts creep slightly under sustained tangential load, so the upper end keeps
            resting objects from sliding on slopes that would hold them in reality. Torsional
            0.02 m is about (2/3) x mu x patch radius for a 3-4 cm contact patch, so boxes do not
            spin on the spot; rolling 0.001 m damps cans and fruit rolling (unused at
            ``condim`` 4, active at 6).
        condim: contact dimensionality: 4 = normal + 2-D sliding + torsional friction.
        solref: (time constant [s], damping ratio [-]) of the contact spring. 0.01 s is five
            2 ms steps (MuJoCo wants at least two) and halves the default 0.02 s, so a box
            settles with about 4x less static penetration; damping ratio 1 is critical, no bounce.
        solimp: (dmin, dmax, width [m], midpoint, power) impedance. 0.95 -> 0.99 over 1 mm of
            penetration makes contacts harder than the default (0.9, 0.95, 0.001) so small
            light objects stay within a fraction of a millimetre of the surface.
        margin: contact detection margin in [m]; 0 keeps resting contacts exactly at the
            surface (the packer plans with touching surfaces).
    """

    friction: tuple[float, float, float] = (0.8, 0.02, 0.001)
    condim: int = 4
    solref: tuple[float, float] = (0.01, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.95, 0.99, 0.001, 0.5, 2.0)
    margin: float = 0.0

    def __post_init__(self) -> None:
        values = (*self.friction, *self.solref, *self.solimp, self.margin)
        if len(self.friction) != 3 or len(self.solref) != 2 or len(self.solimp) != 5:
            raise InvalidInputError(
                "BodyParams needs 3 friction, 2 solref and 5 solimp values, got "
                f"{len(self.friction)}, {len(self.solref)} and {len(self.solimp)}"
            )
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            raise InvalidInputError(f"BodyParams values must be finite numbers, got {self!r}")
        if min(self.friction) < 0 or self.margin < 0:
            raise InvalidInputError(f"BodyParams friction and margin must be >= 0, got {self!r}")
        if self.condim not in (1, 3, 4, 6):
            raise InvalidInputError(f"BodyParams.condim must be 1, 3, 4 or 6, got {self.condim}")


DEFAULT_BODY_PARAMS = BodyParams()
"""The default contact parameters (immutable)."""


def _vector(value: object, size: int, what: str, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidInputError(f"object {name!r}: {what} is not numeric: {value!r}") from None
    if arr.shape != (size,) or not np.isfinite(arr).all():
        raise InvalidInputError(
            f"object {name!r}: {what} must be {size} finite numbers, got {arr.tolist()}"
        )
    return arr


def _add_mesh(spec: mujoco.MjSpec, name: str, mesh: TriangleMesh) -> None:
    spec.add_mesh(
        name=name,
        uservert=mesh.vertices.reshape(-1).tolist(),
        userface=mesh.faces.reshape(-1).tolist(),
        inertia=mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL,
    )


def add_object_body(
    spec: mujoco.MjSpec,
    name: str,
    hulls: Sequence[TriangleMesh],
    mass: float,
    com: np.ndarray | None,
    pos: Sequence[float],
    quat: Sequence[float],
    visual: TriangleMesh | None = None,
    rgba: Sequence[float] = (0.7, 0.7, 0.7, 1.0),
    params: BodyParams = DEFAULT_BODY_PARAMS,
) -> mujoco.MjsBody:
    """Adds a free-floating object to the world body of ``spec``.

    Args:
        spec: the spec to extend (its compiler must keep ``inertiafromgeom`` at auto or false,
            the default, so the explicit inertial is used).
        name: unique object name, prefix of every element added.
        hulls: convex collision pieces in the body frame [m] (one mesh asset + geom each).
        mass: total mass in [kg].
        com: centre of mass in the body frame [m], or None for the hulls' volumetric centroid.
        pos: body origin in the world frame [m].
        quat: body orientation, unit quaternion (w, x, y, z) (normalised here).
        visual: optional display mesh in the body frame [m]: group 2, no collision, no mass.
        rgba: colour, four values in [0, 1].
        params: contact parameters of the collision geoms.

    Returns:
        The new body (with a free joint named ``"<name>/free"``).

    Raises:
        InvalidInputError: naming the object, for an empty or all-degenerate hull list, a
            non-positive or non-finite mass, non-finite pose or com, a bad colour, a duplicate
            name or a spec that would ignore the explicit inertial.
    """
    if not isinstance(name, str) or not name:
        raise InvalidInputError(f"object name must be a non-empty string, got {name!r}")
    if spec.body(name) is not None:
        raise InvalidInputError(f"object {name!r}: a body with this name already exists")
    if spec.compiler.inertiafromgeom == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE:
        raise InvalidInputError(
            f"object {name!r}: spec.compiler.inertiafromgeom is TRUE, which would override the "
            "explicit mass; use AUTO (the default)"
        )
    hulls = list(hulls)
    if not hulls:
        raise InvalidInputError(f"object {name!r}: needs at least one collision hull")
    if not all(isinstance(h, TriangleMesh) for h in hulls):
        raise InvalidInputError(f"object {name!r}: hulls must be TriangleMesh instances")
    if visual is not None and not isinstance(visual, TriangleMesh):
        raise InvalidInputError(f"object {name!r}: visual must be a TriangleMesh or None")
    if isinstance(mass, bool) or not isinstance(mass, (int, float, np.floating)) or not (
        math.isfinite(mass) and mass > 0
    ):
        raise InvalidInputError(f"object {name!r}: mass must be a positive number of kg, "
                                f"got {mass!r}")
    com_arr = None if com is None else _vector(com, 3, "com", name)
    pos_arr = _vector(pos, 3, "pos", name)
    quat_arr = _vector(quat, 4, "quat", name)
    norm = float(np.linalg.norm(quat_arr))
    if norm < 1e-9:
        raise InvalidInputError(f"object {name!r}: quat must be non-zero, got {quat_arr.tolist()}")
    rgba_arr = _vector(rgba, 4, "rgba", name)
    if rgba_arr.min() < 0 or rgba_arr.max() > 1:
        raise InvalidInputError(
            f"object {name!r}: rgba must lie in [0, 1], got {rgba_arr.tolist()}"
        )
    try:
        props = hull_mass_properties(hulls, float(mass), com_arr)
    except InvalidInputError as exc:
        raise InvalidInputError(f"object {name!r}: {exc}") from None

    body = spec.worldbody.add_body(name=name, pos=pos_arr.tolist(),
                                   quat=(quat_arr / norm).tolist())
    body.add_freejoint(name=f"{name}/free")
    body.explicitinertial = True
    body.mass = props.mass
    body.ipos = props.com.tolist()
    inertia = props.inertia
    body.fullinertia = [inertia[0, 0], inertia[1, 1], inertia[2, 2],
                        inertia[0, 1], inertia[0, 2], inertia[1, 2]]
    for i in props.kept:
        mesh_name = f"{name}/hull{i}"
        _add_mesh(spec, mesh_name, hulls[i])
        body.add_geom(
            name=mesh_name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh_name,
            group=3, contype=1, conaffinity=1, density=0.0, rgba=rgba_arr.tolist(),
            friction=list(params.friction), condim=params.condim, solref=list(params.solref),
            solimp=list(params.solimp), margin=params.margin,
        )
    if visual is not None:
        _add_mesh(spec, f"{name}/visual", visual)
        body.add_geom(
            name=f"{name}/visual", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"{name}/visual",
            group=2, contype=0, conaffinity=0, density=0.0, rgba=rgba_arr.tolist(),
        )
    return body
