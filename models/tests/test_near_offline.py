import numpy as np

from e2enav_train.near_offline import binned, closest_return


def test_closest_return_ignores_no_returns():
    lidar = np.array([[np.inf, 0.4, np.nan, 1.0], [np.inf, np.inf, np.inf, np.inf]], np.float32)
    c = closest_return(lidar)
    assert c[0] == np.float32(0.4) and np.isinf(c[1])


def test_binned_compares_expert_and_policy_per_bin():
    closest = np.array([0.15, 0.15, 0.6, 0.6])
    expert = np.array([[0.0, 1.0], [0.2, -1.0], [0.2, 0.0], [0.2, 0.5]])
    policy = np.array([[0.2, 0.5], [0.2, -0.5], [0.2, 0.0], [0.1, 0.5]])
    rows = {tuple(r["closest_m"]): r for r in binned(closest, expert, policy)}
    near = rows[(0.12, 0.2)]
    assert near["frames"] == 2
    assert near["stop_share_expert"] == 0.5 and near["stop_share_policy"] == 0.0
    assert np.isclose(near["abs_w_expert"], 1.0) and np.isclose(near["abs_w_policy"], 0.5)
    assert np.isclose(near["rmse_v"], np.sqrt(0.02))
    far = rows[(0.5, np.inf)]
    assert far["frames"] == 2 and np.isclose(far["v_policy"], 0.15)
    assert (0.2, 0.25) not in rows  # empty bins are left out
