"""The twin executor of ``sdfpack pack``: one body for every arrival of the sequence."""

from __future__ import annotations

import argparse

from rich.console import Console

from planner.catalog import builtin_shapes
from planner.container import ContainerSpec
from sdfpack.twin_setup import twin_executor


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
