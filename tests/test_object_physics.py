"""Physical sanity of processed objects, measured in MuJoCo: each one dropped alone on a flat
floor in its chosen upright pose comes to rest within 5 mm and 5 degrees of that pose.

Round objects are held to the same bound: their pose is the steadiest facet of the scan's
hull (:func:`objectlib.pose.tilt_rise`), where they do come to rest when set down. They are
also flagged ``rolls`` (balls, most fruit, tools with round handles) because a nudge rolls
them away; the shared-set test checks that flag, so the packer can be told.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from objectlib.cache import ObjectCache
from objectlib.pipeline import builtin_entries, import_entries
from objectlib.records import ImportOptions
from planner.container import ContainerSpec
from sdfpack.objects import load_object_set
from twin.settle import drop_on_floor

SHARED_OBJECTS = Path(__file__).resolve().parents[2] / "shared" / "objects" / "ycb"


def _assert_rests_upright(objects: dict) -> None:
    failures = []
    for name, obj in objects.items():
        result = drop_on_floor(obj.hulls, obj.mass, obj.com)
        if not (result.position_drift <= 0.005 and result.tilt <= math.radians(5)):
            failures.append(f"{name}: drift {result.position_drift * 1000:.1f} mm, "
                            f"tilt {math.degrees(result.tilt):.1f} deg")
    assert not failures, "; ".join(failures)


def test_some_builtin_objects_rest_in_their_pose(tmp_path: Path) -> None:
    names = {"shoe_box", "soda_can", "jam_jar", "book", "hex_candle", "mug"}
    entries = [e for e in builtin_entries() if e.name in names]
    summary = import_entries(entries, ImportOptions(decompose=True), ObjectCache(tmp_path))
    assert set(summary.objects) == names
    _assert_rests_upright(summary.objects)


@pytest.mark.slow
@pytest.mark.skipif(not SHARED_OBJECTS.is_dir(), reason="../shared/objects/ycb is not here")
def test_every_shared_object_rests_in_its_chosen_pose() -> None:
    loaded = load_object_set(str(SHARED_OBJECTS), ContainerSpec(),
                             options=ImportOptions(decompose=True), workers=2)
    assert not loaded.skipped
    _assert_rests_upright(loaded.objects)
    rolls = {n for n, o in loaded.objects.items() if o.shape.metadata["rolls"]}
    balls = {"053_mini_soccer_ball", "054_softball", "055_baseball", "056_tennis_ball",
             "057_racquetball", "058_golf_ball"}
    boxes = {"003_cracker_box", "004_sugar_box", "008_pudding_box", "009_gelatin_box",
             "036_wood_block", "061_foam_brick", "077_rubiks_cube"}
    assert balls <= rolls and not boxes & rolls, sorted(rolls)


@pytest.mark.slow
def test_every_builtin_object_rests_in_its_pose() -> None:
    loaded = load_object_set("builtin", ContainerSpec(), options=ImportOptions(decompose=True),
                             workers=2)
    _assert_rests_upright(loaded.objects)
