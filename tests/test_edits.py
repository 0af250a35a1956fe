"""Editing the candidate set (viewer/edits.py) and mapping a dragged rectangle's screen corners
to image pixels (viewer/display.py), without a browser."""

import numpy as np
import pytest
from viser.transforms import SO3

from core_model.data.scene import MAX_REGIONS, Scene
from viewer.display import screen_to_plane
from viewer.edits import CandidateEdits, EditError

IMAGE = np.zeros((100, 200, 3), np.uint8)
BOXES = np.array([[10, 10, 50, 50], [60, 20, 120, 90], [0, 0, 200, 100]], np.float32)


def edits(features: bool = False) -> CandidateEdits:
    feats = np.arange(3 * 4, dtype=np.float32).reshape(3, 4) if features else None
    return CandidateEdits.of(Scene(boxes=BOXES, image=IMAGE, features=feats))


def test_a_drawn_box_is_clipped_to_the_image_and_scored_as_the_last_region():
    e = edits()
    k = e.add((250, 120, 150, 60))          # corners in any order, partly outside
    assert k == 3 and e.edited
    np.testing.assert_array_equal(e.boxes[3], [150, 60, 200, 100])
    assert len(e.scene()) == 4 and e.scene().image is IMAGE


def test_a_sliver_or_a_box_outside_the_image_is_refused_and_nothing_changes():
    e = edits()
    with pytest.raises(EditError, match="at least 4 x 4 pixels"):
        e.add((10, 10, 12, 40))
    with pytest.raises(EditError, match="this drag gave 0 x"):
        e.add((300, 10, 400, 40))
    assert not e.edited and len(e.boxes) == 3


def test_move_delete_and_restore():
    e = edits()
    e.move(0, (20, 20, 70, 60))
    e.delete(1)
    np.testing.assert_array_equal(e.boxes, [[20, 20, 70, 60], [0, 0, 200, 100]])
    with pytest.raises(EditError, match="no region 5: the scene has regions 0 to 1"):
        e.delete(5)
    e.delete(0)
    with pytest.raises(EditError, match="last box"):
        e.delete(0)
    e.restore()
    assert not e.edited
    np.testing.assert_array_equal(e.boxes, BOXES)


def test_precomputed_features_follow_deletions_but_refuse_new_geometry():
    e = edits(features=True)
    e.delete(1)
    np.testing.assert_array_equal(e.scene().features[:, 0], [0, 8])
    with pytest.raises(EditError, match="computed outside tdu"):
        e.add((0, 0, 30, 30))
    with pytest.raises(EditError, match="computed outside tdu"):
        e.move(0, (0, 0, 30, 30))
    e.restore()
    assert e.scene().features.shape == (3, 4)


def test_a_scene_at_the_region_limit_takes_no_more_boxes():
    many = np.tile(BOXES[:1], (MAX_REGIONS, 1))
    e = CandidateEdits.of(Scene(boxes=many, image=IMAGE))
    with pytest.raises(EditError, match=f"at most {MAX_REGIONS} regions"):
        e.add((0, 0, 30, 30))


def test_screen_corners_map_to_the_plane_the_camera_looks_at():
    """A camera at -z looking at the origin with -y up (how the page fits the image): the screen
    centre hits the origin, and the corners hit the frustum's corners at that distance."""
    fov, aspect, distance = 0.8, 1.5, 3.0
    wxyz = SO3.from_x_radians(0.0).wxyz      # camera frame = world frame: looks along +z
    position = (0.0, 0.0, -distance)
    np.testing.assert_allclose(screen_to_plane(position, wxyz, fov, aspect, 0.5, 0.5),
                               [0, 0, 0], atol=1e-12)
    half_h = distance * np.tan(fov / 2)
    np.testing.assert_allclose(screen_to_plane(position, wxyz, fov, aspect, 0.0, 0.0),
                               [-half_h * aspect, -half_h, 0], atol=1e-12)
    np.testing.assert_allclose(screen_to_plane(position, wxyz, fov, aspect, 1.0, 0.75),
                               [half_h * aspect, half_h / 2, 0], atol=1e-12)
    turned = SO3.from_y_radians(np.pi).wxyz  # looking away from the plane
    assert screen_to_plane(position, turned, fov, aspect, 0.5, 0.5) is None
