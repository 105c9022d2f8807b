import numpy as np

import pytest

from e2enav_train.data import (chunk_batch, episode_bounds, make_chunks, near_obstacle_weights, omega_weights,
                              startup_weights, window_index)


def test_window_padding_repeats_first_frame():
    np.testing.assert_array_equal(window_index(10, 10), [10] * 8)
    np.testing.assert_array_equal(window_index(13, 10), [10, 10, 10, 10, 10, 11, 12, 13])
    np.testing.assert_array_equal(window_index(20, 10), np.arange(13, 21))


def test_chunks_cover_every_frame_once_and_windows_match():
    episode = np.array([0] * 5 + [1] * 23 + [2] * 9)
    b = episode_bounds(episode)
    np.testing.assert_array_equal(b, [[0, 5], [5, 28], [28, 37]])
    ch = make_chunks(b, 6)
    frames, win, targets, win_frames = chunk_batch(ch)
    np.testing.assert_array_equal(np.sort(targets), np.arange(len(episode)))
    for t, wf, w in zip(targets, win_frames, win):
        es = b[np.searchsorted(b[:, 1], t, side="right"), 0]
        np.testing.assert_array_equal(wf, window_index(t, es))
        np.testing.assert_array_equal(frames[w], wf)  # extractor rows point at the right frames
    # extractor runs on each frame at most once per chunk (+ <= 7 context frames)
    assert len(frames) <= len(episode) + 7 * len(ch)


def test_omega_weights_favour_rare_turns():
    cmd = np.zeros((1000, 2), np.float32)
    cmd[:50, 1] = 2.0
    w = omega_weights(cmd)
    assert abs(w.mean() - 1.0) < 1e-5
    assert w[0] > w[-1] * 3


def test_all_windows_equals_window_index_per_frame():
    import numpy as np
    from e2enav_train.data import all_windows, window_index
    bounds = np.array([[0, 3], [3, 12], [12, 13]])
    ref = np.stack([window_index(t, s) for s, e in bounds for t in range(s, e)])
    np.testing.assert_array_equal(all_windows(bounds, 8), ref)
    assert all_windows(np.zeros((0, 2), np.int64)).shape == (0, 8)


def test_near_obstacle_weights_scale_flagged_frames_and_keep_mean_one():
    w = np.array([1.0, 2.0, 1.0, 0.5], np.float32)
    flags = np.array([0, 4, 4 | 1, 2], np.uint8)  # frames 1 and 2 near an obstacle (bit 4)
    out = near_obstacle_weights(w, flags, 3.0)
    assert out.dtype == np.float32
    assert np.isclose(out.mean(), 1.0)
    # near frames gain 3x relative to the others, whatever else their flags say
    assert np.isclose(out[1] / out[0], 6.0) and np.isclose(out[2] / out[0], 3.0)
    assert np.isclose(out[3] / out[0], 0.5)
    assert near_obstacle_weights(w, flags, 1.0) is w  # off: untouched
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="near-weight"):
            near_obstacle_weights(w, flags, bad)


def test_startup_weights_scale_the_first_frames_and_compose_with_near_weight():
    w = np.array([1.0, 1.0, 1.0, 1.0], np.float32)
    flags = np.array([2, 2 | 4, 4, 0], np.uint8)  # frames 0 and 1 in start-up (bit 2), 1 and 2 near
    out = startup_weights(near_obstacle_weights(w, flags, 3.0), flags, 2.0)
    assert np.isclose(out.mean(), 1.0)
    assert np.isclose(out[0] / out[3], 2.0) and np.isclose(out[1] / out[3], 6.0) and np.isclose(out[2] / out[3], 3.0)
    assert startup_weights(w, flags, 1.0) is w
    with pytest.raises(ValueError, match="startup-weight"):
        startup_weights(w, flags, float("nan"))


def test_closest_return_ignores_the_beams_the_network_sees_as_no_return():
    from e2enav_train.data import closest_return
    raw = np.full((3, 360), 2.0, np.float32)
    raw[0, 10] = 0.14                       # a real close return
    raw[1, 5] = 0.05                        # below range_min 0.12: a -1 beam, not a return
    raw[1, 6] = np.inf
    raw[1, 7] = np.nan
    raw[1, 8] = 0.3
    raw[2, :] = np.inf                      # nothing returned at all
    out = closest_return(raw, 0.12, 3.5, rows=2)  # row blocks of 2: the block edge is crossed
    np.testing.assert_allclose(out[:2], [0.14, 0.3])
    assert np.isinf(out[2])


def test_close_weights_scale_frames_inside_the_radius_and_compose():
    from e2enav_train.data import close_weights
    w = np.array([1.0, 1.0, 2.0, 1.0], np.float32)
    closest = np.array([0.1, 0.19, 0.19, np.inf], np.float32)
    out = close_weights(w, closest, 5.0, 0.2)
    assert np.isclose(out.mean(), 1.0)
    assert np.isclose(out[0] / out[3], 5.0) and np.isclose(out[2] / out[1], 2.0)
    assert np.isclose(close_weights(w, closest, 5.0, 0.15)[1] / close_weights(w, closest, 5.0, 0.15)[3], 1.0)
    assert close_weights(w, closest, 1.0, 0.2) is w
    with pytest.raises(ValueError, match="close-weight"):
        close_weights(w, closest, 0.0, 0.2)
    with pytest.raises(ValueError, match="close-range"):
        close_weights(w, closest, 2.0, float("nan"))
