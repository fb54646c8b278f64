"""The twin executor of ``sdfpack pack``: one body for every arrival of the sequence."""

from __future__ import annotations

import argparse

from rich.console import Console

from planner.catalog import builtin_shapes
from planner.container import ContainerSpec
from sdfpack.twin_setup import twin_executor, twin_shapes


def test_every_arrival_gets_a_body_whatever_max_objects_says() -> None:
    # Objects the twin loses do not end an episode, so with --max-objects 1 an episode can
    # still go through the whole sequence: the cell needs a body for each arrival.
    container = ContainerSpec()
    shapes = builtin_shapes(container)
    names = ["shoe_box", "tea_box", "tea_box", "soup_can", "pudding_box", "tissue_box",
             "tea_box", "milk_carton"]
    args = argparse.Namespace(mode="physics", objects="builtin", max_objects=1, rehearse=True)
    executor = twin_executor(args, container, [shapes[n] for n in names], Console(quiet=True))
    try:
        assert [o.name for o in executor.objects] == names
        assert len(executor.bodies) == len(names)
        for name in names:  # every arrival finds its own free body
            executor._arrival(name)
    finally:
        executor.close()


def test_no_nudge_and_a_clearance_reach_the_executor_and_the_planner_shapes() -> None:
    container = ContainerSpec()
    shapes = builtin_shapes(container)
    names = ["milk_carton", "soup_can"]  # 7 x 7 cm: one more cell with 4 mm of slack
    args = argparse.Namespace(mode="physics", objects="builtin", max_objects=None,
                              rehearse=True, nudge=False)
    executor = twin_executor(args, container, [shapes[n] for n in names], Console(quiet=True))
    try:
        assert not executor.nudger.params.enabled
        tight = twin_shapes([shapes[n] for n in names], executor, 0.0)
        roomy = twin_shapes([shapes[n] for n in names], executor, 0.004)
    finally:
        executor.close()
    for a, b in zip(tight, roomy, strict=True):
        assert all(ob.footprint[0] >= oa.footprint[0] and ob.footprint[1] >= oa.footprint[1]
                   for oa, ob in zip(a.orientations, b.orientations, strict=True))
    assert any(ob.footprint != oa.footprint for a, b in zip(tight, roomy, strict=True)
               for oa, ob in zip(a.orientations, b.orientations, strict=True))
