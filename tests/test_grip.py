"""Where the suction cup holds an object presented upright or lying (twin.grip)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from planner.rests import QUARTER_TURNS, UPRIGHT, quaternion_matrix
from twin.grip import grip_for, top_above


def _box(size: tuple[float, float, float]) -> np.ndarray:
    """Vertices of a box standing on z = 0, centred in x and y."""
    return np.asarray(trimesh.creation.box(extents=size).vertices) + [0, 0, size[2] / 2]


def test_upright_the_cup_holds_the_object_librarys_suction_point() -> None:
    box = _box((0.10, 0.06, 0.04))
    grip = grip_for([box], np.array([0, 0, 0.02]), np.array([0.0, 0.0, 0.04]))
    assert grip.rest == UPRIGHT
    assert np.allclose(grip.suction_point, [0, 0, 0.04]) and np.allclose(grip.offset, [0, 0, 0.04])
    assert grip.hang == pytest.approx(0.04) and grip.lowest == pytest.approx(0.0)
    assert grip.radius == pytest.approx(np.hypot(0.05, 0.03))


@pytest.mark.parametrize("turn", QUARTER_TURNS)
def test_a_box_laid_down_is_held_on_the_face_that_is_up_above_its_centre(turn) -> None:
    size = (0.10, 0.06, 0.04)
    box, com = _box(size), np.array([0.0, 0.0, 0.02])
    grip = grip_for([box], com, np.array([0.0, 0.0, 0.04]), turn)
    rotation = quaternion_matrix(turn)
    turned = box @ rotation.T
    centre = rotation @ com
    assert np.allclose(grip.offset[:2], centre[:2])  # the load hangs straight below the cup
    assert grip.offset[2] == pytest.approx(turned[:, 2].max())  # on the top face
    assert np.allclose(rotation @ grip.suction_point, grip.offset)
    assert grip.hang == pytest.approx(np.ptp(turned[:, 2]))
    assert grip.lowest == pytest.approx(turned[:, 2].min())
    # the contact is on the box's face that turned up: +-y for a turn about x, +-x about y
    axis = 1 if abs(turn[1]) > 0 else 0
    assert abs(grip.suction_point[axis]) == pytest.approx(size[axis] / 2)


def test_a_can_on_its_flank_is_held_on_the_flank_and_hangs_its_diameter() -> None:
    can = trimesh.creation.cylinder(radius=0.03, height=0.10, sections=64)
    points = np.asarray(can.vertices) + [0, 0, 0.05]
    grip = grip_for([points], np.array([0, 0, 0.05]), np.array([0.0, 0.0, 0.10]),
                    QUARTER_TURNS[0])
    assert grip.hang == pytest.approx(0.06, abs=1e-4)
    assert np.hypot(grip.suction_point[0], grip.suction_point[1]) == pytest.approx(0.03,
                                                                                    abs=1e-4)
    assert grip.suction_point[2] == pytest.approx(0.05)  # half way up the can
    assert grip.radius == pytest.approx(np.hypot(0.05, 0.03), abs=1e-3)


def test_the_top_above_a_point_outside_every_piece_is_none() -> None:
    box = _box((0.02, 0.02, 0.02))
    assert top_above([box], np.array([0.0, 0.0])) == pytest.approx(0.02)
    assert top_above([box], np.array([0.05, 0.0])) is None
    assert top_above([box, box + [0.05, 0, 0.01]], np.array([0.05, 0.0])) == pytest.approx(0.03)
    assert top_above([np.zeros((4, 3))], np.array([0.0, 0.0])) is None  # no volume


def test_with_nothing_above_the_centre_of_mass_the_cup_takes_the_nearest_high_point() -> None:
    """Two blocks side by side with a gap: the centre of mass is in the gap, so the contact
    is a real point of the hulls (not one in the air above the gap)."""
    left, right = _box((0.02, 0.04, 0.04)) - [0.03, 0, 0], _box((0.02, 0.04, 0.04)) + [0.03, 0, 0]
    grip = grip_for([left, right], np.array([0.0, 0.0, 0.02]), np.zeros(3), QUARTER_TURNS[0])
    turned = np.concatenate([left, right]) @ quaternion_matrix(QUARTER_TURNS[0]).T
    assert np.min(np.linalg.norm(turned - grip.offset, axis=1)) < 1e-9
    assert grip.offset[2] == pytest.approx(turned[:, 2].max())
