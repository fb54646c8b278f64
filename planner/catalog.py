"""The built-in object set: everyday products generated as meshes by code.

Sizes follow real products (retail packaging and produce). Every object rests in a stable
pose (flat base, or the natural rest of round produce), is between 3 cm and 25 cm along
each axis and at most 19.5 cm tall, so it fits both the 32x32x30 cm container of the paper
and a 45x32x20 cm one. Where a real product is thinner than 3 cm (chocolate bar, notebook)
the entry is a small stack or multipack, noted in its ``note``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache

import numpy as np

from planner.container import ContainerSpec
from planner.errors import InvalidInputError, UnknownNameError
from planner.meshgen import TriangleMesh, box, extrude, regular_polygon
from planner.rasterize import shape_from_mesh
from planner.revolution import revolve, spheroid
from planner.shapes import DEFAULT_YAWS, ObjectShape

SEGMENTS = 40
"""Angular segments of the revolved objects (keeps meshes under ~1500 faces)."""


@dataclass(frozen=True, eq=False)
class CatalogEntry:
    """One built-in object type.

    Attributes:
        name: unique product-like name.
        category: one of box, can, bottle, jar, cup, bowl, round, flat, prism.
        mesh: closed mesh in the object's frame (lowest point at z = 0, centred in x, y) [m].
        color_rgb: display colour, each channel in [0, 1].
        density: mean density of the closed volume in [kg/m^3].
        note: what the entry models, where it departs from the named product.
    """

    name: str
    category: str
    mesh: TriangleMesh
    color_rgb: tuple[float, float, float]
    density: float
    note: str = ""

    @property
    def mass(self) -> float:
        """Mass in [kg] from volume and density."""
        return self.mesh.volume * self.density


# ----------------------------------------------------------------------------- shape helpers


def _normalized(mesh: TriangleMesh) -> TriangleMesh:
    """Moves the bounding-box centre to x = y = 0 and the lowest point to z = 0."""
    lo, hi = mesh.bounds
    return mesh.translated(np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]]))


def _revolve(points: list[tuple[float, float]]) -> TriangleMesh:
    """Revolves an (r, z) profile [m], dropping repeated consecutive points."""
    kept = [points[0]]
    for p in points[1:]:
        if math.dist(p, kept[-1]) > 1e-9:
            kept.append(p)
    return revolve(np.asarray(kept, dtype=np.float64), SEGMENTS)


def _can(d: float, h: float, bottom_inset: float = 0.002, top_inset: float = 0.002,
         bottom_taper: float = 0.002, top_taper: float = 0.002) -> TriangleMesh:
    """Cylindrical can of diameter ``d`` and height ``h`` with tapered ends [m]."""
    r = d / 2
    return _revolve([(0, 0), (r - bottom_inset, 0), (r, bottom_taper), (r, h - top_taper),
                     (r - top_inset, h), (0, h)])


def _bottle(d: float, h: float, neck_d: float, cap_d: float, cap_h: float,
            body: float = 0.6, shoulder: float = 0.75) -> TriangleMesh:
    """Round bottle: body to ``body * h``, cosine shoulder to ``shoulder * h``, neck, cap [m]."""
    r, rn, rc = d / 2, neck_d / 2, cap_d / 2
    z0, z1 = body * h, shoulder * h
    pts = [(0.0, 0.0), (r - 0.003, 0.0), (r, 0.003), (r, z0)]
    for t in (0.25, 0.5, 0.75):
        pts.append((rn + (r - rn) * (1 + math.cos(math.pi * t)) / 2, z0 + (z1 - z0) * t))
    pts += [(rn, z1), (rn, h - cap_h), (rc, h - cap_h), (rc, h), (0.0, h)]
    return _revolve(pts)


def _jar(d: float, h: float, lid_d: float, lid_h: float, shoulder_h: float = 0.008
         ) -> TriangleMesh:
    """Jar with a short shoulder and a screw lid on top [m]."""
    r, rl = d / 2, lid_d / 2
    neck = min(rl, r) - 0.002
    zl = h - lid_h
    return _revolve([(0, 0), (r - 0.003, 0), (r, 0.003), (r, zl - shoulder_h), (neck, zl),
                     (rl, zl), (rl, h), (0, h)])


def _vessel(outer: list[tuple[float, float]], wall: float, base: float) -> TriangleMesh:
    """Open-top vessel from its outer (r, z) wall, bottom to rim, with wall thickness [m]."""
    rs, zs = np.array([p[0] for p in outer]), np.array([p[1] for p in outer])
    inner = [(r - wall, z) for r, z in outer if z > base + 1e-6]
    bottom_r = float(np.interp(base, zs, rs)) - wall
    return _revolve([(0.0, 0.0), *outer, *reversed(inner), (bottom_r, base), (0.0, base)])


def _cup(bottom_d: float, top_d: float, h: float, wall: float, base: float) -> TriangleMesh:
    """Straight-walled (possibly tapered) open cup [m]."""
    rb, rt = bottom_d / 2, top_d / 2
    return _vessel([(rb - 0.002, 0.0), (rb, 0.002), (rt, h)], wall, base)


def _upside_down(mesh: TriangleMesh) -> TriangleMesh:
    """The mesh turned over (half a turn about x), back on the floor."""
    flip = np.diag([1.0, -1.0, -1.0])  # a proper rotation: faces keep their orientation
    return _normalized(TriangleMesh(mesh.vertices @ flip.T, mesh.faces))


def _bowl(foot_d: float, top_d: float, h: float, wall: float, base: float) -> TriangleMesh:
    """Bowl with an elliptic outer wall from a flat foot to a vertical rim [m]."""
    rb, rt = foot_d / 2, top_d / 2
    s = np.linspace(0.0, 1.0, 9)
    outer = [(rb + (rt - rb) * math.sin(math.pi / 2 * t), h * (1 - math.cos(math.pi / 2 * t)))
             for t in s]
    return _vessel(outer, wall, base)


def _fruit(d: float, h: float, flat: float = 0.0) -> TriangleMesh:
    """Round produce: spheroid of diameter ``d`` and height ``h``, optional flat spot [m]."""
    return spheroid(d / 2, h, segments=SEGMENTS, rings=16, flat_base=flat)


def _lying_spheroid(d: float, length: float) -> TriangleMesh:
    """Elongated produce lying on its side (long axis along y) [m]."""
    upright = spheroid(d / 2, length, segments=SEGMENTS, rings=16)
    rot_x = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    return _normalized(upright.transformed(rot_x, np.zeros(3)))


def _prism_y(section_xz: list[tuple[float, float]], length: float) -> TriangleMesh:
    """Prism lying along y with cross-section ``(x, z)`` points [m]."""
    poly = np.array([(x, -z) for x, z in section_xz])
    standing = extrude(poly, length, center=False)
    rot_x = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # z -> y, y -> -z
    return _normalized(standing.transformed(rot_x, np.zeros(3)))


def _rounded_rect(w: float, d: float, r: float, h: float, n: int = 6) -> TriangleMesh:
    """Prism with a rounded-rectangle base (corner radius ``r``, ``n`` steps a corner) [m]."""
    pts: list[tuple[float, float]] = []
    corners = ((w / 2 - r, d / 2 - r), (-w / 2 + r, d / 2 - r),
               (-w / 2 + r, -d / 2 + r), (w / 2 - r, -d / 2 + r))
    for k, (cx, cy) in enumerate(corners):
        for t in np.linspace(0.0, math.pi / 2, n + 1):
            a = k * math.pi / 2 + t
            p = (cx + r * math.cos(a), cy + r * math.sin(a))
            if not pts or math.dist(p, pts[-1]) > 1e-9:
                pts.append(p)
    if math.dist(pts[0], pts[-1]) < 1e-9:
        pts.pop()
    return extrude(np.asarray(pts), h)


def _star(outer: float, inner: float, points: int, h: float) -> TriangleMesh:
    """Star-shaped (non-convex) prism [m]."""
    k = np.arange(2 * points)
    radius = np.where(k % 2 == 0, outer, inner)
    a = math.pi / 2 + math.pi * k / points
    return extrude(np.c_[radius * np.cos(a), radius * np.sin(a)], h)


def _heart(width: float, h: float, n: int = 40) -> TriangleMesh:
    """Heart-shaped (non-convex) prism of the given width [m]."""
    t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    x = 16 * np.sin(t) ** 3
    y = 13 * np.cos(t) - 5 * np.cos(2 * t) - 2 * np.cos(3 * t) - np.cos(4 * t)
    return extrude(np.c_[x, y] * (width / 32.0), h)


# ----------------------------------------------------------------------------- the object set

_Spec = tuple[str, str, Callable[[], TriangleMesh], tuple[float, float, float], float, str]

_SPECS: tuple[_Spec, ...] = (
    # boxes: (x, y, z) in the resting pose
    ("cereal_box", "box", lambda: box(0.245, 0.175, 0.060), (0.90, 0.75, 0.20), 160.0,
     "family cereal box lying on its broad face"),
    ("cracker_box", "box", lambda: box(0.213, 0.163, 0.072), (0.85, 0.20, 0.15), 200.0,
     "YCB cracker box lying flat"),
    ("tissue_box", "box", lambda: box(0.240, 0.120, 0.085), (0.55, 0.75, 0.90), 120.0, ""),
    ("tissue_cube", "box", lambda: box(0.115, 0.115, 0.130, chamfer=0.004), (0.95, 0.80, 0.85),
     110.0, "cube tissue box, rounded vertical edges"),
    ("shoe_box", "box", lambda: box(0.250, 0.150, 0.095), (0.75, 0.60, 0.45), 150.0,
     "children's shoe box"),
    ("milk_carton", "box",
     lambda: _prism_y([(-0.035, 0), (0.035, 0), (0.035, 0.130), (0, 0.155), (-0.035, 0.130)],
                      0.070), (0.95, 0.95, 0.95), 950.0, "500 ml gable-top carton"),
    ("juice_box", "box", lambda: box(0.063, 0.040, 0.105), (0.95, 0.60, 0.10), 950.0,
     "200 ml drink carton"),
    ("sugar_box", "box", lambda: box(0.092, 0.045, 0.176), (0.95, 0.95, 0.80), 650.0,
     "1 lb sugar box standing"),
    ("pudding_box", "box", lambda: box(0.110, 0.089, 0.035), (0.55, 0.35, 0.20), 550.0, ""),
    ("tea_box", "box", lambda: box(0.125, 0.075, 0.065), (0.20, 0.45, 0.25), 180.0,
     "25 tea bags"),
    ("toothpaste_box", "box", lambda: box(0.190, 0.045, 0.037), (0.90, 0.15, 0.15), 400.0, ""),
    ("pasta_box", "box", lambda: box(0.125, 0.060, 0.190), (0.15, 0.30, 0.70), 350.0,
     "500 g penne box standing"),
    ("butter_pack", "box", lambda: box(0.115, 0.070, 0.033), (0.95, 0.85, 0.45), 950.0,
     "250 g butter block"),
    ("soap_bar", "box", lambda: box(0.095, 0.065, 0.035, chamfer=0.012), (0.85, 0.90, 0.95),
     1050.0, "boxed soap bar, clipped corners"),
    ("phone_box", "box", lambda: box(0.165, 0.085, 0.055), (0.10, 0.10, 0.10), 300.0, ""),
    ("foam_brick", "box", lambda: box(0.075, 0.050, 0.050), (0.85, 0.15, 0.15), 30.0,
     "YCB foam brick"),
    ("wood_block", "box", lambda: box(0.085, 0.085, 0.190), (0.80, 0.65, 0.45), 600.0,
     "YCB wood block standing"),
    ("rubiks_cube", "box", lambda: box(0.057, 0.057, 0.057, chamfer=0.002), (0.20, 0.60, 0.20),
     500.0, ""),
    # cans
    ("soda_can", "can", lambda: _can(0.066, 0.122, 0.008, 0.006, 0.010, 0.012),
     (0.85, 0.05, 0.05), 850.0, "355 ml beverage can"),
    ("energy_drink_can", "can", lambda: _can(0.058, 0.155, 0.006, 0.005, 0.008, 0.010),
     (0.15, 0.20, 0.60), 850.0, "slim 250 ml can"),
    ("soup_can", "can", lambda: _can(0.066, 0.101), (0.85, 0.20, 0.15), 1050.0,
     "YCB tomato soup can"),
    ("tuna_can", "can", lambda: _can(0.085, 0.033), (0.25, 0.45, 0.75), 1000.0, ""),
    ("beans_can", "can", lambda: _can(0.075, 0.110), (0.25, 0.50, 0.80), 1050.0, ""),
    ("coffee_can", "can", lambda: _can(0.102, 0.140, 0.004, 0.004, 0.004, 0.004),
     (0.20, 0.35, 0.70), 600.0, "YCB master chef can"),
    ("paint_can", "can", lambda: _can(0.110, 0.120, 0.0, 0.008, 0.0, 0.006), (0.70, 0.70, 0.72),
     1300.0, "1 l paint can"),
    ("cookie_tin", "can", lambda: _can(0.200, 0.065, 0.004, 0.004, 0.004, 0.004),
     (0.10, 0.25, 0.55), 450.0, "Danish butter cookie tin"),
    ("chips_can", "can", lambda: _can(0.075, 0.160, 0.0, 0.0, 0.0, 0.0), (0.85, 0.10, 0.10),
     250.0, "short potato-chip tube"),
    ("potted_meat_can", "can", lambda: box(0.100, 0.050, 0.084, chamfer=0.010),
     (0.20, 0.30, 0.60), 1100.0, "YCB potted meat can, rectangular"),
    # bottles
    ("water_bottle", "bottle", lambda: _bottle(0.065, 0.190, 0.028, 0.030, 0.015),
     (0.70, 0.85, 0.95), 900.0, "330 ml water bottle"),
    ("wine_bottle", "bottle", lambda: _bottle(0.056, 0.195, 0.022, 0.024, 0.030, 0.55, 0.70),
     (0.15, 0.35, 0.15), 1100.0, "187 ml piccolo wine bottle"),
    ("beer_bottle", "bottle", lambda: _bottle(0.064, 0.190, 0.026, 0.027, 0.008, 0.50, 0.78),
     (0.45, 0.25, 0.05), 1150.0, "330 ml steinie bottle"),
    ("ketchup_bottle", "bottle", lambda: _bottle(0.070, 0.190, 0.040, 0.045, 0.030, 0.55, 0.80),
     (0.80, 0.10, 0.05), 1050.0, "round squeeze bottle"),
    ("soy_sauce_bottle", "bottle", lambda: _bottle(0.052, 0.150, 0.020, 0.026, 0.025),
     (0.25, 0.15, 0.10), 1150.0, "150 ml table bottle"),
    ("hot_sauce_bottle", "bottle", lambda: _bottle(0.032, 0.110, 0.014, 0.018, 0.020, 0.50, 0.70),
     (0.80, 0.25, 0.10), 1100.0, "60 ml sauce bottle"),
    ("pill_bottle", "bottle", lambda: _bottle(0.045, 0.080, 0.038, 0.047, 0.018, 0.65, 0.70),
     (0.95, 0.60, 0.15), 400.0, ""),
    ("shampoo_bottle", "bottle", lambda: _rounded_rect(0.075, 0.040, 0.018, 0.185),
     (0.30, 0.70, 0.80), 1000.0, "oval 250 ml bottle as a rounded prism"),
    ("mustard_bottle", "bottle", lambda: _rounded_rect(0.096, 0.058, 0.025, 0.190),
     (0.95, 0.85, 0.10), 650.0, "YCB mustard bottle body as a rounded prism"),
    # jars
    ("jam_jar", "jar", lambda: _jar(0.072, 0.095, 0.068, 0.015), (0.65, 0.10, 0.20), 1300.0,
     "370 g jam jar"),
    ("peanut_butter_jar", "jar", lambda: _jar(0.085, 0.120, 0.078, 0.020), (0.75, 0.55, 0.30),
     1100.0, "16 oz jar"),
    ("spice_jar", "jar", lambda: _jar(0.044, 0.102, 0.040, 0.020), (0.55, 0.35, 0.15), 700.0,
     ""),
    ("honey_jar", "jar", lambda: _jar(0.065, 0.090, 0.058, 0.014), (0.95, 0.70, 0.15), 1400.0,
     ""),
    ("mason_jar", "jar", lambda: _jar(0.086, 0.132, 0.070, 0.014, 0.015), (0.80, 0.90, 0.95),
     1000.0, "pint mason jar"),
    ("baby_food_jar", "jar", lambda: _jar(0.055, 0.065, 0.058, 0.012), (0.95, 0.90, 0.75),
     1100.0, ""),
    ("butter_tub", "jar", lambda: _jar(0.115, 0.060, 0.118, 0.012, 0.004), (0.95, 0.90, 0.50),
     900.0, "500 g margarine tub"),
    # cups (mesh volume is the wall material)
    ("mug", "cup", lambda: _cup(0.082, 0.082, 0.095, 0.005, 0.008), (0.95, 0.95, 0.92), 2300.0,
     "ceramic mug without handle"),
    ("paper_cup", "cup", lambda: _cup(0.060, 0.090, 0.115, 0.0015, 0.003), (0.95, 0.95, 0.95),
     700.0, "12 oz paper cup"),
    ("espresso_cup", "cup",
     lambda: _upside_down(_cup(0.050, 0.062, 0.056, 0.004, 0.007)), (0.95, 0.95, 0.95), 2300.0,
     "upside down: its 42 mm floor leaves a 21 mm suction cup no room, its bottom is flat"),
    ("glass_tumbler", "cup", lambda: _cup(0.065, 0.078, 0.100, 0.003, 0.012),
     (0.85, 0.92, 0.95), 2500.0, ""),
    ("yogurt_cup", "cup",
     lambda: _revolve([(0, 0), (0.028, 0), (0.036, 0.066), (0.039, 0.066), (0.039, 0.070),
                       (0, 0.070)]), (0.95, 0.95, 0.85), 1000.0, "sealed 150 g yogurt cup"),
    # bowls
    ("bowl", "bowl", lambda: _bowl(0.080, 0.160, 0.055, 0.004, 0.006), (0.85, 0.25, 0.20),
     1200.0, "YCB bowl"),
    ("cereal_bowl", "bowl", lambda: _bowl(0.070, 0.140, 0.065, 0.005, 0.007), (0.90, 0.90, 0.85),
     2300.0, ""),
    ("salad_bowl", "bowl", lambda: _bowl(0.110, 0.240, 0.100, 0.006, 0.008), (0.60, 0.40, 0.25),
     700.0, "wooden salad bowl"),
    ("ramekin", "bowl", lambda: _cup(0.085, 0.090, 0.050, 0.005, 0.008), (0.95, 0.95, 0.95),
     2300.0, ""),
    # round produce and balls (natural rest)
    ("apple", "round", lambda: _fruit(0.075, 0.070, 0.012), (0.75, 0.10, 0.10), 850.0, ""),
    ("orange", "round", lambda: _fruit(0.075, 0.072, 0.008), (0.95, 0.55, 0.05), 900.0, ""),
    ("grapefruit", "round", lambda: _fruit(0.110, 0.100, 0.012), (0.95, 0.70, 0.35), 900.0, ""),
    ("melon_small", "round", lambda: _fruit(0.140, 0.130, 0.020), (0.85, 0.80, 0.55), 950.0,
     "cantaloupe"),
    ("peach", "round", lambda: _fruit(0.065, 0.062, 0.006), (0.95, 0.65, 0.45), 950.0, ""),
    ("onion", "round", lambda: _fruit(0.080, 0.065, 0.010), (0.80, 0.60, 0.35), 950.0, ""),
    ("lemon", "round", lambda: _lying_spheroid(0.058, 0.085), (0.95, 0.90, 0.20), 900.0,
     "lying on its side"),
    ("tennis_ball", "round", lambda: _fruit(0.067, 0.067), (0.80, 0.90, 0.20), 370.0, ""),
    ("baseball", "round", lambda: _fruit(0.074, 0.074), (0.95, 0.95, 0.92), 680.0, ""),
    # flat items
    ("book", "flat", lambda: box(0.198, 0.129, 0.032), (0.30, 0.35, 0.60), 700.0,
     "paperback lying flat"),
    ("notebook", "flat", lambda: box(0.210, 0.148, 0.030), (0.20, 0.20, 0.25), 650.0,
     "A5 five-subject spiral notebook"),
    ("dvd_case", "flat", lambda: box(0.190, 0.135, 0.030), (0.10, 0.10, 0.12), 350.0,
     "multi-disc DVD case"),
    ("chocolate_bar", "flat", lambda: box(0.155, 0.076, 0.033), (0.45, 0.25, 0.15), 1200.0,
     "stack of three 100 g bars"),
    ("tablet_box", "flat", lambda: box(0.250, 0.180, 0.045), (0.95, 0.95, 0.95), 250.0,
     "tablet retail box"),
    # prisms
    ("toblerone", "prism",
     lambda: _prism_y([(-0.0175, 0), (0.0175, 0), (0, 0.031)], 0.210), (0.95, 0.85, 0.35),
     1100.0, "100 g bar lying on a side face"),
    ("hex_candle", "prism", lambda: extrude(regular_polygon(0.040, 6), 0.100),
     (0.95, 0.90, 0.80), 900.0, "hexagonal pillar candle"),
    ("cheese_wedge", "prism", lambda: extrude(np.array([(0, 0), (0.11, 0.03), (0, 0.06)]), 0.045),
     (0.95, 0.85, 0.40), 1100.0, "cheese wedge lying flat"),
    ("star_box", "prism", lambda: _star(0.075, 0.040, 5, 0.050), (0.85, 0.70, 0.20), 200.0,
     "star-shaped gift box (non-convex)"),
    ("heart_box", "prism", lambda: _heart(0.180, 0.045), (0.80, 0.10, 0.25), 400.0,
     "heart-shaped chocolate box (non-convex)"),
)


@cache
def builtin_catalog() -> tuple[CatalogEntry, ...]:
    """Returns the built-in object set, always the same objects in the same order."""
    return tuple(
        CatalogEntry(name=name, category=category, mesh=build(), color_rgb=color,
                     density=density, note=note)
        for name, category, build, color, density, note in _SPECS
    )


def builtin_names() -> list[str]:
    """Names of the built-in objects in catalog order."""
    return [spec[0] for spec in _SPECS]


def builtin_shapes(container: ContainerSpec, yaws: Sequence[float] = DEFAULT_YAWS,
                   names: Sequence[str] | None = None) -> dict[str, ObjectShape]:
    """Rasterises built-in objects for a container.

    Args:
        container: container whose grid the heightmaps are made for.
        yaws: in-plane rotations in [rad].
        names: objects to build (a single string means one name); ``None`` builds all.

    Returns:
        Object shapes by name, in the order asked for; ``metadata`` holds category, colour,
        density [kg/m^3], mass [kg] and note.

    Raises:
        UnknownNameError: a name is not a built-in object.
        ObjectTooLargeError: an object does not fit the container.
    """
    entries = {e.name: e for e in builtin_catalog()}
    if names is None:
        wanted = list(entries)
    elif isinstance(names, str):
        wanted = [names]
    else:
        wanted = list(names)
    for name in wanted:
        if not isinstance(name, str):
            raise InvalidInputError(f"object names must be strings, got {name!r}")
        if name not in entries:
            raise UnknownNameError("object", name, entries)
    shapes: dict[str, ObjectShape] = {}
    for name in wanted:
        e = entries[name]
        meta = {"category": e.category, "color_rgb": e.color_rgb, "density": e.density,
                "mass": e.mass, "note": e.note, "source": "builtin"}
        shapes[name] = shape_from_mesh(e.mesh, name, container, yaws, metadata=meta)
    return shapes
