"""Views of several sub-maps: what a sub-map's keyframes saw as free space."""
import numpy as np

from ngel.geometry import se3
from ngel.mapping.state import SubMapState
from ngel.mapping.views import observation_weight, seen_free
from ngel.types import Frame, Intrinsics

K = Intrinsics(40.0, 40.0, 15.5, 11.5, 32, 24)


def test_seen_free_is_in_front_of_a_keyframe_depth_inside_its_image():
    anchor = se3.make(np.eye(3), np.array([1.0, 0.0, 0.0]))  # world pose of the sub-map (its anchor)
    sm = SubMapState(anchor)
    depth = np.full((24, 32), 2.0, np.float32)
    depth[:, :4] = 0.0  # invalid depth in the left columns
    sm.add_keyframe(0, Frame(0, 0.0, np.zeros((24, 32, 3), np.uint8), depth, K, anchor), anchor)
    pts = np.array([[1.0, 0.0, 1.5],       # on the optical axis, in front of the 2 m wall: free
                    [1.0, 0.0, 1.95],      # within the margin of the wall: not free
                    [1.0, 0.0, 3.0],       # behind the wall: never seen
                    [1.0, 0.0, -1.0],      # behind the camera
                    [-0.4, 0.0, 1.0],      # column 40 * -1.4 + 15.5 < 0: outside the image
                    [0.6625, 0.0, 1.0],    # column 2: no valid depth there
                    [0.7625, 0.0, 1.0]])   # column 6, in front of the wall: free
    free = seen_free(sm, pts, margin=0.08)
    np.testing.assert_array_equal(free, [True, False, False, False, False, False, True])


def test_observation_weight_sums_inverse_square_depth_of_keyframes_that_measured_the_surface():
    sm = SubMapState(np.eye(4))
    wall = np.full((24, 32), 2.0, np.float32)
    for kid, z in ((0, 0.0), (1, -1.0)):  # two keyframes on the optical axis, 2 m and 3 m from the wall point
        pose = se3.make(np.eye(3), np.array([0.0, 0.0, z]))
        sm.add_keyframe(kid, Frame(kid, 0.0, np.zeros((24, 32, 3), np.uint8), wall if kid == 0 else wall + 1.0, K, pose), pose)
    far = se3.make(np.eye(3), np.array([0.0, 0.0, -2.0]))  # sees a wall 1 m behind the point: not its surface
    sm.add_keyframe(2, Frame(2, 0.0, np.zeros((24, 32, 3), np.uint8), wall + 3.0, K, far), far)
    pts = np.array([[0.0, 0.0, 2.0],    # on the wall of keyframes 0 and 1
                    [0.0, 0.0, 1.0],    # free space for all three
                    [0.0, 0.0, 2.05]])  # within the margin of the wall
    w = observation_weight(sm, pts, margin=0.08)
    np.testing.assert_allclose(w, [1 / 4 + 1 / 9, 0.0, 1 / 2.05 ** 2 + 1 / 3.05 ** 2])


def test_fuse_renders_observation_weight_picks_the_submap_that_saw_the_wall_up_close():
    """Both sub-maps render the wall 2 m in front of the view; the far observer (a keyframe 4 m
    from it) renders it more decisively, the near one saw its middle from 1 m: the paper's lowest
    sigma^2 takes the far one everywhere, ``observation_weight`` the near one where it saw the wall."""
    from ngel.mapping.views import fuse_renders
    from ngel.types import RenderOutput

    near, far = SubMapState(np.eye(4)), SubMapState(np.eye(4))
    for sm, z in ((near, 1.0), (far, -2.0)):  # cameras on the view's axis, the wall at world z = 2
        pose = se3.make(np.eye(3), np.array([0.0, 0.0, z]))
        sm.add_keyframe(0, Frame(0, 0.0, np.zeros((24, 32, 3), np.uint8), np.full((24, 32), 2.0 - z, np.float32), K, pose), pose)

    def render(unc):
        return RenderOutput(np.full((24, 32), 2.0, np.float32), np.zeros((24, 32, 3), np.float32),
                            np.ones((24, 32), np.float32), np.full((24, 32), unc, np.float32))

    renders = [render(0.12), render(0.05)]
    paper = fuse_renders([near, far], [0, 1], renders, np.eye(4), K)
    assert (paper.submap_index == 1).all()
    ow = fuse_renders([near, far], [0, 1], renders, np.eye(4), K, "observation_weight")
    assert (ow.submap_index[8:15, 10:21] == 0).all()  # the middle of the view: in the near keyframe's image
    assert ow.submap_index[0, 0] == ow.submap_index[23, 31] == 1  # corners: only the far keyframe saw them
