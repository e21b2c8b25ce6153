import numpy as np
import pytest
import torch

from ngel.config import DecoderConfig, OctreeConfig, TrainConfig
from ngel.mapping.exposure import KeyframeExposure
from ngel.mapping.submap import SubMap
from tests.planes import plane_frame, pose

pytestmark = pytest.mark.usefixtures("one_thread")


def _fit(ex: KeyframeExposure, kfs, gain, bias, iters=400, check=None):
    """Fit ``ex`` to colours recorded as ``gain[k] * c + bias[k]`` from a known canonical ``c``."""
    gen = torch.Generator().manual_seed(0)
    opt = torch.optim.Adam([ex.weight], lr=0.05)
    for _ in range(iters):
        c = torch.rand(600, 3, generator=gen)
        ids = torch.tensor(kfs)[torch.randint(0, len(kfs), (600,), generator=gen)]
        target = c.clone()
        for kf in kfs:
            m = ids == kf
            target[m] = gain[kf] * c[m] + bias[kf]
        loss = ((ex.correct(c, ids) - target) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if check is not None:
            check(ex)


def test_known_affine_is_recovered_and_the_anchor_stays_identity():
    ex = KeyframeExposure()
    for kf in (3, 7, 9):
        ex.add(kf)
    gain = {3: torch.ones(3), 7: torch.tensor([0.6, 0.8, 1.3]), 9: torch.tensor([1.2, 1.0, 0.9])}
    bias = {3: torch.zeros(3), 7: torch.tensor([0.05, -0.02, 0.0]), 9: torch.tensor([-0.04, 0.03, 0.06])}
    _fit(ex, [3, 7, 9], gain, bias)
    for kf in (7, 9):
        g, b = ex.gain_bias(kf)
        assert np.allclose(g, gain[kf].numpy(), atol=0.02) and np.allclose(b, bias[kf].numpy(), atol=0.02)
    g0, b0 = ex.gain_bias(3)  # the first keyframe is pinned to the identity (gauge)
    assert np.allclose(g0, 1.0) and np.allclose(b0, 0.0)
    with pytest.raises(KeyError):
        ex.correct(torch.zeros(1, 3), torch.tensor([5]))


def _relit(frame, gain, bias):
    rgb = np.clip(frame.rgb.astype(np.float64) / 255.0 * gain + bias, 0, 1)
    return type(frame)(frame.index, frame.timestamp, (rgb * 255).round().astype(np.uint8), frame.depth, frame.intrinsics,
                       frame.gt_pose)


GAIN, BIAS = np.array([0.7, 0.85, 1.25]), np.array([0.06, 0.0, -0.03])  # keyframe 1's exposure change
POSES = [pose(), pose(0.03, 0.0, 0.03), pose(-0.03, 0.02, -0.03)]


def _relit_submap(n_kf: int, **train) -> SubMap:
    """A sub-map of ``n_kf`` plane keyframes at ``POSES``, keyframe 1 recorded through ``GAIN``, ``BIAS``."""
    sm = SubMap(pose(), OctreeConfig(bound=2.56), DecoderConfig(), TrainConfig(exposure="affine", lr_exposure=0.02, **train))
    for i, c2w in enumerate(POSES[:n_kf]):
        fr = plane_frame(i, c2w)
        sm.add_keyframe(i, _relit(fr, GAIN, BIAS) if i == 1 else fr, c2w)
    return sm


def test_submap_learns_a_keyframes_exposure_change_with_the_map():
    gain, bias, poses = GAIN, BIAS, POSES
    sm = _relit_submap(3, rays_per_iter=600, window=3)
    sm.train(250)
    # compare the learned and the true affine over each channel's observed colour range (the plane's
    # blue channel is constant, so only its value there is determined)
    c = plane_frame(0, poses[0]).rgb.reshape(-1, 3) / 255.0
    ends = np.stack([c.min(0), c.max(0)])
    g, b = sm.exposure.gain_bias(1)
    assert np.abs(ends * g + b - (ends * gain + bias)).max() < 0.03, (g, b)
    g2, b2 = sm.exposure.gain_bias(2)  # an unchanged keyframe keeps (about) the identity
    assert np.abs(ends * g2 + b2 - ends).max() < 0.03, (g2, b2)
    assert sm.memory_breakdown()["decoders"] > sum(p.numel() * 4 for p in sm.decoders.parameters())


def _zero_mean(ex: KeyframeExposure, kfs) -> None:
    a = np.stack([np.log(ex.gain_bias(k)[0]) for k in kfs])
    b = np.stack([ex.gain_bias(k)[1] for k in kfs])
    assert np.abs(a.mean(0)).max() < 1e-6 and np.abs(b.mean(0)).max() < 1e-6, (a.mean(0), b.mean(0))


def test_mean_gauge_holds_at_every_step_and_recovers_a_zero_mean_affine():
    kfs = [3, 7, 9]
    a = {3: torch.tensor([-0.3, 0.1, 0.2]), 7: torch.tensor([0.1, -0.2, 0.05]), 9: torch.tensor([0.2, 0.1, -0.25])}
    b = {3: torch.tensor([0.03, -0.02, 0.0]), 7: torch.tensor([0.01, 0.04, -0.05]), 9: torch.tensor([-0.04, -0.02, 0.05])}
    gain = {k: torch.exp(v) for k, v in a.items()}
    for gauge in ("mean", "first"):
        ex = KeyframeExposure(gauge=gauge)
        for kf in kfs:
            ex.add(kf)
        _fit(ex, kfs, gain, b, check=(lambda e: _zero_mean(e, kfs)) if gauge == "mean" else None)
        err = max(max(np.abs(ex.gain_bias(k)[0] - gain[k].numpy()).max(), np.abs(ex.gain_bias(k)[1] - b[k].numpy()).max())
                  for k in kfs)
        if gauge == "mean":  # the truth is zero-mean, so the mean gauge finds it
            assert err < 0.02, err
        else:  # the first gauge pins keyframe 3 to the identity, which is not its truth
            assert err > 0.1, err
            assert np.allclose(ex.gain_bias(3)[0], 1.0) and np.allclose(ex.gain_bias(3)[1], 0.0)


def test_gradient_reaches_every_row_in_the_mean_gauge_and_not_the_anchor_in_the_first():
    for gauge in ("mean", "first"):
        ex = KeyframeExposure(gauge=gauge)
        for kf in (0, 1, 2):
            ex.add(kf)
        c = torch.full((3, 3), 0.5)
        loss = ((ex.correct(c, torch.tensor([0, 1, 2])) - torch.tensor([[0.2] * 3, [0.6] * 3, [0.8] * 3])) ** 2).sum()
        loss.backward()
        g = ex.weight.grad
        assert g is not None and bool((g[1:].abs() > 0).all())
        if gauge == "mean":
            assert bool((g[0].abs() > 0).all())
            assert torch.allclose(g.sum(0), torch.zeros(6), atol=1e-7)  # the gradient is projected onto the gauge
        else:
            assert bool((g[0] == 0).all())


def test_first_gauge_table_is_the_parameters_with_the_anchor_row_zeroed():
    ex = KeyframeExposure()  # the default gauge
    assert ex.gauge == "first"
    for kf in (4, 5, 6):
        ex.add(kf)
    with torch.no_grad():
        ex.weight.copy_(torch.arange(18, dtype=torch.float32).reshape(3, 6) / 10)
    t = ex._table()
    assert torch.equal(t[0], torch.zeros(6)) and torch.equal(t[1:], ex.weight[1:])
    ex.add(8)  # a new keyframe starts at the identity, the others keep theirs
    assert torch.equal(ex._table()[3], torch.zeros(6)) and torch.equal(ex._table()[1:3], t[1:])


def test_mean_gauge_adding_and_removing_keyframes():
    ex = KeyframeExposure(gauge="mean")
    for kf in (0, 1, 2):
        ex.add(kf)
    opt = torch.optim.Adam([ex.weight], lr=0.05)
    with torch.no_grad():
        ex.weight.copy_(torch.randn(3, 6, generator=torch.Generator().manual_seed(1)) * 0.1 + 0.3)
    before = {k: ex.gain_bias(k) for k in (0, 1, 2)}
    ex.add(5, opt)  # starts at a zero correction and leaves every other correction as it was
    assert np.allclose(ex.gain_bias(5)[0], 1.0, atol=1e-6) and np.allclose(ex.gain_bias(5)[1], 0.0, atol=1e-6)
    for k in (0, 1, 2):
        assert np.allclose(ex.gain_bias(k)[0], before[k][0], atol=1e-6)
        assert np.allclose(ex.gain_bias(k)[1], before[k][1], atol=1e-6)
    assert opt.param_groups[0]["params"][0] is ex.weight
    ex.remove(1)  # a removed keyframe leaves the mean
    _zero_mean(ex, [0, 2, 5])
    with pytest.raises(KeyError):
        ex.correct(torch.zeros(1, 3), torch.tensor([1]))
    with pytest.raises(ValueError):
        KeyframeExposure(gauge="last")  # type: ignore[arg-type]


def test_submap_mean_gauge_puts_the_canonical_colour_between_the_keyframes():
    gain, bias, poses = GAIN, BIAS, POSES
    sm = _relit_submap(3, rays_per_iter=600, window=3, exposure_gauge="mean")
    sm.train(250)
    _zero_mean(sm.exposure, [0, 1, 2])
    c = plane_frame(0, poses[0]).rgb.reshape(-1, 3) / 255.0
    ends = np.stack([c.min(0), c.max(0)])  # the observed colour range of each channel
    (g0, b0), (g1, b1), (g2, b2) = (sm.exposure.gain_bias(k) for k in (0, 1, 2))
    # keyframes 0 and 2 recorded the same colours: equal corrections; keyframe 1 relative to them is the true affine
    assert np.abs(ends * g0 + b0 - (ends * g2 + b2)).max() < 0.03, (g0, b0, g2, b2)
    canon = (ends - b0) / g0  # canonical colour of the channel ends as keyframe 0 recorded them
    assert np.abs(canon * g1 + b1 - (ends * gain + bias)).max() < 0.03, (g1, b1)
    assert np.abs(g0 - 1).max() > 0.03  # the anchor is not pinned: the canonical colour moved off its exposure


@pytest.mark.parametrize("mode", ["train", "freeze", "raw"])
def test_final_refinement_exposure_modes(mode):
    sm = _relit_submap(2, rays_per_iter=300, window=2, exposure_gauge="mean")
    sm.train(20)
    table, feats = sm.exposure.weight.detach().clone(), sm.features.weight.detach().clone()
    lrs = [g["lr"] for g in sm.opt.param_groups]
    sm.train(10, window_ids=sm.keyframe_ids, lr_end=0.1, exposure=mode)
    assert not torch.equal(sm.features.weight, feats)  # the map trains in every mode
    assert torch.equal(sm.exposure.weight, table) == (mode != "train")
    assert (sm.exposure.weight.grad is None) == (mode == "raw")  # raw: the loss does not see the table at all
    assert [g["lr"] for g in sm.opt.param_groups] == lrs  # the rates are restored
    with pytest.raises(ValueError):
        sm.train(1, exposure="never")



@pytest.mark.parametrize("gauge", ["first", "mean"])
def test_at_frame_interpolates_the_keyframes_corrections_in_time(gauge):
    """A view between two keyframes gets their log-gains and biases interpolated by frame index; at a
    keyframe, that keyframe's correction; before the first / after the last, the nearest one's."""
    ex = KeyframeExposure(gauge=gauge)
    assert ex.at_frame(5)[0].tolist() == [1.0, 1.0, 1.0] and ex.at_frame(5)[1].tolist() == [0.0, 0.0, 0.0]
    for k in (10, 20, 40):
        ex.add(k)
    with torch.no_grad():
        ex.weight[:] = torch.tensor([[0.0] * 6, [0.2, 0.1, -0.1, 0.02, 0.0, -0.04], [-0.4, 0.3, 0.1, 0.06, 0.02, 0.0]])
    for k in (10, 20, 40):
        g, b = ex.at_frame(k)
        gk, bk = ex.gain_bias(k)
        np.testing.assert_allclose(g, gk)
        np.testing.assert_allclose(b, bk)
    (g20, b20), (g40, b40) = ex.gain_bias(20), ex.gain_bias(40)
    g, b = ex.at_frame(25)  # a quarter of the way from 20 to 40
    np.testing.assert_allclose(np.log(g), 0.75 * np.log(g20) + 0.25 * np.log(g40), atol=1e-12)
    np.testing.assert_allclose(b, 0.75 * b20 + 0.25 * b40, atol=1e-12)
    np.testing.assert_allclose(ex.at_frame(0)[0], ex.gain_bias(10)[0])
    np.testing.assert_allclose(ex.at_frame(99)[1], b40)


def test_render_sees_the_map_through_a_frames_exposure_only_when_asked():
    """``SubmapManager.render(..., exposure_frame=f)`` applies gain x colour + bias of frame f to each
    sub-map's render (clipped to [0, 1]); without it, or without an exposure model, the canonical colour."""
    from ngel.config import MapperConfig
    from ngel.mapping.manager import SubmapManager
    from ngel.types import Keyframe

    for exposure in ("affine", "none"):
        cfg = MapperConfig(kind="octree")
        cfg.train.exposure, cfg.train.iters_per_keyframe, cfg.train.rays_per_iter = exposure, 3, 300
        m = SubmapManager(cfg)
        for i in (0, 10):
            m.add_keyframe(Keyframe(i, plane_frame(i, pose(0.02 * i)), pose(0.02 * i)))
        sm = m.submaps[0]
        if sm.exposure is not None:
            with torch.no_grad():
                sm.exposure.weight[:] = torch.tensor([[0.0] * 6, [np.log(1.5), 0.0, 0.0, 0.1, 0.0, 0.0]])
        K = plane_frame(0, pose(0.0)).intrinsics
        base = m.render(pose(0.1), K)
        seen = m.render(pose(0.1), K, exposure_frame=10)
        if exposure == "none":
            np.testing.assert_array_equal(seen.rgb, base.rgb)
            continue
        g, b = sm.exposure.at_frame(10)
        np.testing.assert_allclose(seen.rgb, np.clip(base.rgb * g + b, 0, 1), atol=1e-6)
        assert not np.allclose(seen.rgb, base.rgb)
        np.testing.assert_array_equal(seen.depth, base.depth)
