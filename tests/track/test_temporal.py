"""``track.temporal.smooth_in_time`` on trajectories with known answers."""

import numpy as np
import pytest
from mvtrack.track.temporal import smooth_along_surface, smooth_by_speed, smooth_in_time


def _trajectory(t):
    return np.stack([t, 0.5 * t, np.zeros_like(t)], axis=-1)[:, None, :]  # (T, 1, 3)


def test_constant_acceleration_is_kept_exactly_and_noise_is_cut():
    # a parabola is its own local quadratic fit, ends included; white noise of 2 mm loses most
    # of its second difference (the jitter) and lands nearer the truth
    t = np.arange(40, dtype=float)
    path = _trajectory(0.01 * t + 0.002 * t ** 2)  # 1 cm per frame, accelerating 4 mm/frame^2
    for sigma in (1.0, 2.0):
        assert np.abs(smooth_in_time(path, sigma) - path).max() < 1e-9
    rng = np.random.default_rng(0)
    noisy = path + rng.normal(0, 0.002, path.shape)
    jitter = lambda x: np.abs(np.diff(x, 2, axis=0)).mean()  # noqa: E731
    out = smooth_in_time(noisy, 2.0)
    assert jitter(out - path) < 0.25 * jitter(noisy - path)  # the noise's share of the jitter
    err = np.linalg.norm(out - path, axis=-1)[6:-6].mean()
    assert err < 0.6 * np.linalg.norm(noisy - path, axis=-1)[6:-6].mean()


def test_weights_are_a_savitzky_golay_filter_with_gaussian_weights():
    # against numpy's weighted polyfit (a second code path), inside and at the first frame
    x = np.random.default_rng(2).normal(size=(15, 1, 3))
    out = smooth_in_time(x, 1.0)
    for t, frames in ((7, np.arange(4, 11)), (0, np.arange(0, 4))):
        d = frames - t
        w = np.exp(-0.5 * d ** 2.0)
        value = np.polyfit(d, x[frames, 0, 0], 2, w=np.sqrt(w))[-1]  # polyfit weights the residuals
        assert out[t, 0, 0] == pytest.approx(value, abs=1e-12)


def test_zero_sigma_and_single_frame_are_copies():
    x = np.random.default_rng(1).normal(size=(5, 4, 3))
    assert np.array_equal(smooth_in_time(x, 0.0), x)
    assert np.array_equal(smooth_in_time(x[:1], 2.0), x[:1])


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="sigma"):
        smooth_in_time(np.zeros((3, 2, 3)), -1.0)
    with pytest.raises(ValueError, match="vertices"):
        smooth_in_time(np.zeros((3, 2)), 1.0)


def test_held_frames_keep_their_pose_and_stay_out_of_the_windows():
    t = np.arange(20, dtype=float) * 0.01
    x = _trajectory(t)
    valid = np.ones(20, bool)
    x[5] = x[4]  # frame 5 held frame 4's pose
    valid[5] = False
    out = smooth_in_time(x, 1.0, valid=valid)
    assert np.array_equal(out[5], x[5])
    # the line's neighbours of the gap are fitted from line samples only, so they stay on it
    assert np.abs(out - _trajectory(t))[valid].max() < 1e-12
    only_two = np.zeros(20, bool)
    only_two[[10, 11]] = True  # a window with two valid frames fits the line through them
    assert np.abs(smooth_in_time(x, 1.0, valid=only_two)[10] - x[10]).max() < 1e-12


def test_along_the_surface_only_the_tangential_noise_goes():
    # a flat square sheet (normal +z) whose vertices hop in x, y and z from frame to frame: the
    # smoothing along the surface removes the in-plane hops and leaves every frame's z as it was
    g = np.stack(np.meshgrid(np.arange(5.0), np.arange(5.0)), -1).reshape(-1, 2) * 0.01
    v = np.c_[g, np.zeros(len(g))]
    faces = np.array([[i * 5 + j, i * 5 + j + 1, (i + 1) * 5 + j] for i in range(4) for j in range(4)]
                     + [[i * 5 + j + 1, (i + 1) * 5 + j + 1, (i + 1) * 5 + j] for i in range(4) for j in range(4)])
    rng = np.random.default_rng(3)
    x = v[None] + rng.normal(0, 0.001, (30, len(v), 3)) * [1.0, 1.0, 0.0]
    x[:, :, 2] = rng.normal(0, 1e-6, (30, len(v)))  # nearly flat each frame
    out = smooth_along_surface(x, faces, 2.0)
    assert np.abs(out[..., 2] - x[..., 2]).max() < 1e-5  # metres: the normal part stays (to first order)
    inplane = np.abs(np.diff(out[..., :2], 2, axis=0)).mean()
    assert inplane < 0.25 * np.abs(np.diff(x[..., :2], 2, axis=0)).mean()
    # with a normal sigma the normal hops (2 mm) are smoothed too, by their own window
    x[:, :, 2] = rng.normal(0, 0.002, (30, len(v)))
    keep, both = smooth_along_surface(x, faces, 2.0), smooth_along_surface(x, faces, 2.0, normal_sigma=1.0)
    hop = lambda y: np.abs(np.diff(y[..., 2], 2, axis=0)).mean()  # noqa: E731
    assert hop(both) < 0.5 * hop(keep)


def _sheet():
    g = np.stack(np.meshgrid(np.arange(5.0), np.arange(5.0)), -1).reshape(-1, 2) * 0.01
    faces = np.array([[i * 5 + j, i * 5 + j + 1, (i + 1) * 5 + j] for i in range(4) for j in range(4)]
                     + [[i * 5 + j + 1, (i + 1) * 5 + j + 1, (i + 1) * 5 + j] for i in range(4) for j in range(4)])
    return np.c_[g, np.zeros(len(g))], faces


def test_by_speed_keeps_a_fast_motion_and_smooths_a_slow_one():
    # a flat sheet whose vertices hop 1 mm in-plane each frame; slow sheet (0.1 mm/frame drift):
    # the full window, as smooth_along_surface; fast one (a limb at 0.3 m/frame, 30x the
    # speed scale of 1 cm/frame, sinusoidal so the window would bend it): nearly its own path
    v, faces = _sheet()
    rng = np.random.default_rng(4)
    t = np.arange(30.0)
    noise = rng.normal(0, 0.001, (30, len(v), 3)) * [1.0, 1.0, 0.0]
    slow = v[None] + noise + np.c_[1e-4 * t, 0 * t, 0 * t][:, None, :]
    full = smooth_along_surface(slow, faces, 2.0, normal_sigma=1.0)
    out = smooth_by_speed(slow, faces, 2.0, speed_scale=0.01, normal_share=0.5)
    assert np.abs(out - full).max() < 0.3 * np.abs(full - slow).max()
    swing = np.c_[0.3 * 4 * np.sin(t / 4), 0 * t, 0 * t][:, None, :]  # peak speed 0.3 m/frame
    fast = v[None] + noise + swing
    fixed = smooth_along_surface(fast, faces, 2.0, normal_sigma=1.0)
    adaptive = smooth_by_speed(fast, faces, 2.0, speed_scale=0.01, normal_share=0.5)
    truth = v[None] + swing
    err = lambda y: np.linalg.norm(y - truth, axis=-1)[3:-3].mean()  # noqa: E731
    assert err(adaptive) < 0.5 * err(fixed)  # metres: the fixed window cuts the swing


def test_by_speed_leaves_held_frames_alone():
    v, faces = _sheet()
    x = np.repeat(v[None], 10, axis=0) + np.random.default_rng(5).normal(0, 1e-3, (10, len(v), 3)) * [1, 1, 0]
    valid = np.ones(10, bool)
    valid[4] = False
    out = smooth_by_speed(x, faces, 2.0, speed_scale=0.01, valid=valid)
    assert np.array_equal(out[4], x[4])
