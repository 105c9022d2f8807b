import json

import pytest

from e2enav_train.eval_outcomes import OutcomeError, compare, contact_stats, counts, from_dir, from_table, near_stats, route_stats


def _run(tmp_path, name, outcomes):
    """An eval folder with one episode per (guards, world): outcomes {(guards, world): outcome}."""
    d = tmp_path / name
    d.mkdir()
    for (guards, world), o in outcomes.items():
        stem = f"cnn_lstm_{'raw' if guards == 'off' else 'guarded'}_{world}"
        (d / f"{stem}.episodes.jsonl").write_text(json.dumps({"outcome": o}) + "\n")
    return d


def test_fixed_and_lost_worlds_against_another_run(tmp_path):
    a = from_dir(_run(tmp_path, "a", {("off", "w0"): "success", ("off", "w1"): "collision", ("off", "w2"): "success", ("on", "w0"): "success"}))
    b = from_dir(_run(tmp_path, "b", {("off", "w0"): "collision", ("off", "w1"): "success", ("off", "w2"): "success"}))
    assert counts(a)["off"] == {"success": 2, "collision": 1}
    r = compare(a, b, "off")
    assert (r["common"], r["run"], r["base"], r["fixed"], r["lost"]) == (3, 2, 2, ["w0"], ["w1"])
    assert compare(a, b, "on")["common"] == 0


def test_a_committed_table_reads_its_first_row_per_world(tmp_path):
    p = tmp_path / "t.txt"
    p.write_text("policy    guards world  eps success collide timeout\n"
                 "cnn_lstm  off    w0     1   0.000   1.000   0.000\n"
                 "cnn_lstm  on     w0     1   0.000   0.000   1.000\n"
                 "cnn_lstm  off    family(2) 2 0.500 0.500 0.000\n"
                 "cnn_lstm  off    w0     1   1.000   0.000   0.000\n")
    t = from_table(p)
    assert t == {("off", "w0", 0): "collision", ("on", "w0", 0): "timeout"}
    with pytest.raises(OutcomeError, match="no one-episode rows"):
        (tmp_path / "e.txt").write_text("nothing here\n")
        from_table(tmp_path / "e.txt")


def test_a_folder_without_episodes_is_refused_by_name(tmp_path):
    with pytest.raises(OutcomeError, match="no \\*.episodes.jsonl"):
        from_dir(tmp_path)


def test_near_stats_count_only_close_guards_off_steps(tmp_path):
    d = _run(tmp_path, "n", {("off", "w0"): "collision"})
    steps = [{"min_range": 0.10, "v": 0.20, "w": 0.5, "v_expert": 0.0, "w_expert": 1.0},
             {"min_range": 0.12, "v": 0.02, "w": -0.5, "v_expert": 0.0, "w_expert": 1.0},
             {"min_range": 0.50, "v": 0.22, "w": 0.0, "v_expert": 0.22, "w_expert": 0.0}]
    (d / "cnn_lstm_raw_w0.trace.jsonl").write_text("\n".join(json.dumps(s) for s in steps))
    (d / "cnn_lstm_guarded_w0.trace.jsonl").write_text(json.dumps(steps[0]))
    s = near_stats(d, 0.15)
    assert s["steps"] == 2 and s["mean_v_policy"] == pytest.approx(0.11) and s["stops_policy"] == 0.5
    assert s["stops_expert"] == 1.0 and s["turn_steps"] == 2 and s["turn_agreement"] == 0.5


def test_contacts_name_the_struck_cylinders_bearing_and_the_last_command(tmp_path):
    worlds = tmp_path / "worlds"
    worlds.mkdir()
    # w0: a post just left of dead ahead of the last pose (the robot turns away, right); w1: one to its left; w2: no post near (a wall)
    for name, c in (("w0", (1.2, 1.02)), ("w1", (1.0, 1.2)), ("w2", (5.0, 5.0))):
        (worlds / f"{name}.toml").write_text(f'name = "{name}"\n[[circle]]\ncenter = [{c[0]}, {c[1]}]\nradius = 0.08\n')
    run = _run(tmp_path, "r", {("off", "w0"): "collision", ("off", "w1"): "collision", ("off", "w2"): "collision",
                               ("off", "w3"): "success", ("on", "w0"): "collision"})
    last = {"x": 1.0, "y": 1.0, "theta": 0.0, "v": 0.2, "min_range": 0.1}
    for name, w, we in (("w0", -0.2, 0.8), ("w1", 0.4, -0.9), ("w2", 0.0, 0.0)):
        rows = [dict(last, episode=0, step=0, x=0.5, w=0.0, w_expert=0.0), dict(last, episode=0, step=1, w=w, w_expert=we)]
        (run / f"cnn_lstm_raw_{name}.trace.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    s = contact_stats(run, worlds)
    assert (s["contacts"], s["not_at_a_cylinder"]) == (2, 1)
    assert s["bearing_deg"] == {"0-30": 1, "30-60": 0, "60-120": 1, "120-180": 0}
    assert abs(s["mean_abs_w_policy"] - 0.3) < 1e-9 and abs(s["mean_abs_w_expert"] - 0.85) < 1e-9
    assert s["turn_as_expert"] == 0.0 and s["turn_toward_cylinder"] == 0.5  # w1: turned left into the post on its left
    (run / "cnn_lstm_raw_w0.trace.jsonl").write_text("")
    with pytest.raises(OutcomeError, match="no steps"):
        contact_stats(run, worlds)


def test_route_stats_count_early_plans_jumps_behind_and_turns_per_outcome(tmp_path):
    d = _run(tmp_path, "r", {("on", "w0"): "success", ("on", "w1"): "timeout", ("off", "w0"): "collision"})
    # w0: plans every 5 ticks, the subgoal steady ahead, a straight drive.
    # w1: a plan 1 tick after another (early), the subgoal jumping 1 m to behind the robot, a full turn driven.
    def tel(goals, src="cnn_lstm"):
        return "".join(json.dumps({"goal_id": 1, "source": src, "policy_goal": g, "policy_goal_odom": o}) + "\n" for g, o in goals)
    (d / "cnn_lstm_guarded_w0.plans.jsonl").write_text("".join(json.dumps({"tick": t}) + "\n" for t in (3, 8, 13)))
    (d / "cnn_lstm_guarded_w0.telemetry.jsonl").write_text(json.dumps({"goal_id": 0, "source": "none"}) + "\n" + tel([([0.6, 0.0, 0.0], [1.0, 0.0, 0.0])] * 3))
    (d / "cnn_lstm_guarded_w0.trace.jsonl").write_text("".join(json.dumps({"theta": 0.0}) + "\n" for _ in range(3)))
    (d / "cnn_lstm_guarded_w1.plans.jsonl").write_text("".join(json.dumps({"tick": t}) + "\n" for t in (3, 8, 9)))
    (d / "cnn_lstm_guarded_w1.telemetry.jsonl").write_text(tel([([0.6, 0.0, 0.0], [1.0, 0.0, 0.0]), ([-0.5, 0.1, 0.0], [0.0, 0.0, 0.0]), ([-0.5, 0.1, 0.0], [0.0, 0.0, 0.0])]))
    (d / "cnn_lstm_guarded_w1.trace.jsonl").write_text("".join(json.dumps({"theta": th}) + "\n" for th in (0.0, 2.0, 4.0, 6.0, 6.2832)))
    s = route_stats(d)
    ok, bad = s["success"], s["other"]
    assert (ok["episodes"], ok["ticks"], ok["plans"], ok["early_plans"], ok["jumps"], ok["far_off_ticks"]) == (1, 3, 3, 0, 0, 0)
    assert ok["turns_per_episode"] == pytest.approx(0.0)
    assert (bad["early_plans"], bad["jumps"], bad["jumps_behind"], bad["far_off_ticks"], bad["policy_ticks"]) == (1, 1, 1, 2, 3)
    assert bad["turns_per_episode"] == pytest.approx(1.0, abs=1e-4) and bad["early_share"] == pytest.approx(1 / 3)
    (d / "cnn_lstm_guarded_w1.episodes.jsonl").write_text('{"outcome": "timeout"}\n{"outcome": "success"}\n')
    with pytest.raises(OutcomeError, match="one-episode runs"):
        route_stats(d)
