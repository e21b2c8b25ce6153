import numpy as np

from ngel.render.fusion import (UNOBSERVED, fuse_by_anchor_distance, fuse_min_uncertainty, fuse_observation_weight,
                               occluded_unseen)
from ngel.types import RenderOutput


def _r(depth, unc, color):
    h, w = depth.shape
    return RenderOutput(depth.astype(np.float32), np.full((h, w, 3), color, np.float32),
                        np.ones((h, w), np.float32), unc.astype(np.float32))


def test_fusion_picks_lower_uncertainty_per_pixel():
    a = _r(np.full((2, 3), 1.0), np.array([[0.01, 0.2, UNOBSERVED], [0.1, 0.1, 0.05]]), 0.1)
    b = _r(np.full((2, 3), 2.0), np.array([[0.02, 0.1, 0.2], [0.05, UNOBSERVED, 0.06]]), 0.9)
    f = fuse_min_uncertainty([a, b], [3, 7])
    np.testing.assert_array_equal(f.submap_index, [[3, 7, 7], [7, 3, 3]])
    np.testing.assert_array_equal(f.depth, [[1, 2, 2], [2, 1, 1]])
    np.testing.assert_allclose(f.rgb[0, 1], 0.9)
    np.testing.assert_allclose(f.uncertainty, np.minimum(a.uncertainty, b.uncertainty))


def test_unobserved_everywhere_gives_no_submap():
    a = _r(np.zeros((1, 2)), np.full((1, 2), UNOBSERVED), 0.0)
    f = fuse_min_uncertainty([a], [0])
    assert (f.submap_index == -1).all()


def test_anchor_distance_fusion_prefers_nearest_observing_submap():
    a = _r(np.full((1, 2), 1.0), np.array([[0.2, UNOBSERVED]]), 0.1)
    b = _r(np.full((1, 2), 2.0), np.array([[0.01, 0.01]]), 0.9)
    f = fuse_by_anchor_distance([a, b], [0, 1], distances=[0.5, 3.0])
    # pixel 0: a is nearer and observed (despite higher sigma^2); pixel 1: a did not observe it
    np.testing.assert_array_equal(f.submap_index, [[0, 1]])


def test_render_behind_a_surface_it_never_saw_counts_as_unobserved():
    """b renders a far wall (3 m) more confidently than a renders the near one (1 m): min sigma^2
    alone takes b; when b's keyframes never saw a's wall point as free space, a wins there."""
    a = _r(np.full((1, 2), 1.0), np.array([[0.10, 0.10]]), 0.1)
    b = _r(np.full((1, 2), 3.0), np.array([[0.02, 0.02]]), 0.9)
    assert (fuse_min_uncertainty([a, b], [0, 1]).submap_index == 1).all()
    asked = []

    def seen_free(j, u, v, depth):
        asked.append((j, u.tolist(), v.tolist(), depth.tolist()))
        return u == 1  # b saw pixel 1's near point as free (it carved a's wall there), not pixel 0's

    f = fuse_min_uncertainty([a, b], [0, 1], seen_free=seen_free, margin=0.1)
    np.testing.assert_array_equal(f.submap_index, [[0, 1]])
    np.testing.assert_array_equal(f.depth, [[1.0, 3.0]])
    assert asked == [(1, [0, 1], [0, 0], [1.0, 1.0])]  # only b is asked, about a's depth


def test_occlusion_needs_a_surface_in_front_beyond_the_margin():
    a = _r(np.array([[1.0, 2.95, 1.0]]), np.array([[0.1, 0.1, 0.1]]), 0.1)
    a.acc[0, 2] = 0.2  # no surface: a's ray barely hit anything there
    b = _r(np.full((1, 3), 3.0), np.array([[0.02, 0.02, 0.02]]), 0.9)
    never = lambda j, u, v, d: np.zeros(len(u), bool)  # noqa: E731
    occ = occluded_unseen([a, b], never, margin=0.1)
    np.testing.assert_array_equal(occ[1], [[True, False, False]])  # 2.95 vs 3.0: the same surface
    assert not occ[0].any()


def test_one_render_is_fused_without_asking_about_free_space():
    """One sub-map (the octree mapper, make bench): the fusion is the render itself."""
    a = _r(np.array([[1.0, 0.0]]), np.array([[0.1, UNOBSERVED]]), 0.3)

    def never_called(j, u, v, d):
        raise AssertionError("seen_free called for a single render")

    f = fuse_min_uncertainty([a], [4], seen_free=never_called, margin=0.1)
    np.testing.assert_array_equal(f.depth, a.depth)
    np.testing.assert_array_equal(f.submap_index, [[4, -1]])


def test_observation_weight_fusion_prefers_the_render_observed_most():
    """b renders the same wall more decisively (lower sigma^2) than a, but a's keyframes observed
    it far more (nearer, more often): a wins where both observe; b alone where a did not; sigma^2
    decides where neither has an observation weight."""
    a = _r(np.full((1, 4), 1.0), np.array([[0.15, UNOBSERVED, 0.15, 0.15]]), 0.1)
    b = _r(np.full((1, 4), 1.02), np.full((1, 4), 0.05), 0.9)
    assert (fuse_min_uncertainty([a, b], [0, 1]).submap_index == 1).all()
    asked = []

    def weight(j, u, v, depth):
        asked.append((j, u.tolist()))
        return np.where(u == 2, 0.0, [5.0, 0.3][j])

    f = fuse_observation_weight([a, b], [0, 1], weight)
    np.testing.assert_array_equal(f.submap_index, [[0, 1, 1, 0]])
    assert asked == [(0, [0, 2, 3]), (1, [0, 2, 3])]  # only where both observe
    np.testing.assert_allclose(f.uncertainty, [[0.15, 0.05, 0.05, 0.15]])


def test_observation_weight_fusion_keeps_the_occlusion_test_and_one_render():
    a = _r(np.full((1, 2), 1.0), np.array([[0.10, 0.10]]), 0.1)
    b = _r(np.full((1, 2), 3.0), np.array([[0.02, 0.02]]), 0.9)
    never = lambda j, u, v, d: np.zeros(len(u), bool)  # noqa: E731
    heavy_b = lambda j, u, v, d: np.full(len(u), [0.1, 9.0][j])  # noqa: E731
    # b's far wall is behind a's, at points b never saw free: b counts as unobserved before weights
    f = fuse_observation_weight([a, b], [0, 1], heavy_b, seen_free=never, margin=0.1)
    np.testing.assert_array_equal(f.submap_index, [[0, 0]])

    def never_called(j, u, v, d):
        raise AssertionError("called for a single render")

    f = fuse_observation_weight([a], [4], never_called, seen_free=never_called, margin=0.1)
    np.testing.assert_array_equal(f.submap_index, [[4, 4]])
