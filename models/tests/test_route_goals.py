import json

import numpy as np
import pytest

from e2enav_train.route_goals import RelabelError, policy_goals, relabel_eval, relabel_shard


def _write(tmp_path, n=4, shift=0.0):
    """A one-episode rollout shard and the eval files of its runtime: goal 10 m ahead recorded,
    subgoals 1 m ahead fed; a no-goal tick and a watchdog tick that must be skipped."""
    shard = tmp_path / "rollouts" / "cnn_lstm_raw_w"
    shard.mkdir(parents=True)
    np.save(shard / "episode.npy", np.zeros(n, np.int64))
    np.save(shard / "goal.npy", np.tile(np.float32([10.0, 0.0, 0.0]), (n, 1)))
    (shard / "meta.json").write_text(json.dumps({"frames": n}))
    ev = tmp_path / "rollout_eval_0"
    ev.mkdir()
    tel = [{"trigger": "scan", "goal_id": 0, "status": "no_goal", "policy_goal": [0, 0, 0], "v": 0.0, "w": 0.0}]
    trace = []
    for i in range(n):
        tel.append({"trigger": "scan", "goal_id": 1, "status": "policy", "policy_goal": [1.0, 0.1 * i, -0.1 * i],
                    "v": 0.2, "w": 0.01 * i})
        if i == 1:
            tel.append({"trigger": "watchdog", "goal_id": 1, "status": "stale", "policy_goal": [9, 9, 9], "v": 0.0, "w": 0.0})
        trace.append({"episode": 0, "step": i, "v": 0.2, "w": 0.01 * i + shift})
    (ev / "cnn_lstm_raw_w.telemetry.jsonl").write_text("\n".join(json.dumps(t) for t in tel))
    (ev / "cnn_lstm_raw_w.trace.jsonl").write_text("\n".join(json.dumps(t) for t in trace))
    return shard, ev


def test_relabel_puts_the_fed_subgoal_in_and_keeps_the_recorded_goal(tmp_path):
    shard, ev = _write(tmp_path)
    r = relabel_shard(shard, ev)
    g = np.load(shard / "goal.npy")
    np.testing.assert_allclose(g[:, 0], 1.0)
    np.testing.assert_allclose(g[:, 1], [0.0, 0.1, 0.2, 0.3], atol=1e-6)
    np.testing.assert_allclose(np.load(shard / "goal_real.npy")[:, 0], 10.0)
    assert r["frames"] == 4 and r["real_goal_median_m"] == pytest.approx(10.0)
    assert "subgoal" in json.loads((shard / "meta.json").read_text())["goal_input"]
    # idempotent: a second pass checks against the kept original and writes the same
    relabel_eval(tmp_path / "rollouts", ev)
    np.testing.assert_array_equal(np.load(shard / "goal.npy"), g)
    np.testing.assert_allclose(np.load(shard / "goal_real.npy")[:, 0], 10.0)


def test_relabel_refuses_steps_that_do_not_match(tmp_path):
    shard, ev = _write(tmp_path, shift=0.05)
    with pytest.raises(RelabelError, match="differs from the trace"):
        relabel_shard(shard, ev)
    assert not (shard / "goal_real.npy").exists()  # nothing written
    np.testing.assert_allclose(np.load(shard / "goal.npy")[:, 0], 10.0)


def test_relabel_refuses_a_frame_count_mismatch_and_split_shards(tmp_path):
    shard, ev = _write(tmp_path)
    np.save(shard / "episode.npy", np.zeros(5, np.int64))
    with pytest.raises(RelabelError, match="goal.npy: shape"):
        relabel_shard(shard, ev)
    split = tmp_path / "rollouts" / "cnn_lstm_raw_w.shard0"
    split.mkdir()
    with pytest.raises(RelabelError, match="split across runtimes"):
        relabel_shard(split, ev)


def test_policy_goals_groups_scan_ticks_by_goal():
    tel = [{"trigger": "scan", "goal_id": g, "status": "policy", "policy_goal": [g, 0, 0], "v": 0.1, "w": 0.0}
           for g in (1, 1, 2)]
    out = policy_goals(tel)
    assert [g for g, _, _ in out] == [1, 2] and out[0][1].shape == (2, 3)
