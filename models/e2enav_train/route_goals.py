"""Route-layer rollouts: the subgoal the policy saw as the recorded goal input.

With the route layer on, the runtime feeds the policy a subgoal on its path (within the training
range of goals), but the simulator records the real goal in its DAgger frames: on a BARN-like
task that is up to 10 m away (median 5.7 m over the fixed-task rollouts), where the
demonstrations' goals are within 3 m (95th percentile 2.6 m). Trained on as recorded, such frames
teach a mapping the deployed policy never uses. The runtime's telemetry has, per tick, the goal
the policy got (`policy_goal`, robot frame); this module puts it in the frame's `goal.npy`
(the recorded goal kept as `goal_real.npy`), after checking tick by tick that the telemetry and
the simulator's trace are the same steps (same executed command). The label stays the expert's
command in that state.

    python -m e2enav_train.route_goals --rollouts DIR --evals DIR [--evals DIR ...]
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from .jsonl import read_jsonl


class RelabelError(ValueError):
    pass


def _jsonl(p: Path) -> list[dict]:
    return read_jsonl(p, RelabelError)


def policy_goals(telemetry: list[dict]) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Per goal (in order): (goal_id, [T,3] the policy's goal per scan tick, [T,2] the executed (v, w))."""
    out: list[tuple[int, list, list]] = []
    for t in telemetry:
        if t.get("trigger") != "scan" or int(t.get("goal_id", 0)) == 0 or t.get("status") == "no_goal":
            continue
        g = int(t["goal_id"])
        if not out or out[-1][0] != g:
            out.append((g, [], []))
        out[-1][1].append(t["policy_goal"])
        out[-1][2].append((t["v"], t["w"]))
    return [(g, np.asarray(a, np.float32).reshape(-1, 3), np.asarray(c, np.float64).reshape(-1, 2)) for g, a, c in out]


def relabel_shard(shard: Path, eval_dir: Path, tol: float = 1e-4) -> dict:
    """Rewrite `shard`'s goal.npy with the telemetry's policy goals; returns a summary. Refuses
    (RelabelError, naming the file) unless every episode's scan ticks match its frames one to one
    and the executed commands agree with the trace within `tol`. Idempotent: the original stays in
    goal_real.npy and is the one checked and replaced again."""
    shard, eval_dir = Path(shard), Path(eval_dir)
    stem = shard.name
    if ".shard" in stem:
        raise RelabelError(f"{shard}: a shard of a world split across runtimes; their telemetry is one file "
                           "and the ticks cannot be told apart (run such rollouts with one runtime per world)")
    tel_p, trace_p = eval_dir / f"{stem}.telemetry.jsonl", eval_dir / f"{stem}.trace.jsonl"
    for p in (tel_p, trace_p):
        if not p.exists():
            raise RelabelError(f"{p}: not found (the eval run that wrote {shard})")
    goals = policy_goals(_jsonl(tel_p))
    trace = _jsonl(trace_p)
    episode = np.load(shard / "episode.npy")
    real_p = shard / "goal_real.npy"
    real = np.load(real_p) if real_p.exists() else np.load(shard / "goal.npy")
    if real.shape != (len(episode), 3):
        raise RelabelError(f"{shard}/goal.npy: shape {real.shape}, expected ({len(episode)}, 3)")
    starts = np.flatnonzero(np.r_[True, np.diff(episode) != 0])
    ends = np.r_[starts[1:], len(episode)]
    by_ep: dict[int, list] = {}
    for t in trace:
        by_ep.setdefault(int(t["episode"]), []).append((t["v"], t["w"]))
    trace_eps = [np.asarray(v, np.float64) for _, v in sorted(by_ep.items())]
    if not (len(goals) == len(starts) == len(trace_eps)):
        raise RelabelError(f"{shard}: {len(starts)} episodes in the frames, {len(goals)} goals in {tel_p.name}, "
                           f"{len(trace_eps)} episodes in {trace_p.name}")
    new = np.empty_like(real, dtype=np.float32)
    worst = 0.0
    for j, (s, e) in enumerate(zip(starts, ends)):
        gid, pg, executed = goals[j]
        n = e - s
        if len(pg) != n or len(trace_eps[j]) != n:
            raise RelabelError(f"{shard}: episode {j} has {n} frames, goal {gid} {len(pg)} scan ticks in "
                               f"{tel_p.name}, {len(trace_eps[j])} steps in {trace_p.name}")
        d = float(np.abs(executed - trace_eps[j]).max()) if n else 0.0
        if not d <= tol:
            raise RelabelError(f"{shard}: episode {j}: the telemetry's executed command differs from the trace's by "
                               f"{d:.3g} (> {tol}): not the same steps")
        if not np.isfinite(pg).all():
            raise RelabelError(f"{tel_p}: non-finite policy_goal in goal {gid}")
        worst = max(worst, d)
        new[s:e] = pg
    if not real_p.exists():
        np.save(real_p, real)
    np.save(shard / "goal.npy", new)
    meta_p = shard / "meta.json"
    meta = json.loads(meta_p.read_text())
    meta["goal_input"] = "subgoal: the runtime's policy_goal per tick (route_goals.py); recorded goal in goal_real.npy"
    meta_p.write_text(json.dumps(meta, indent=2))
    return {"shard": str(shard), "frames": int(len(episode)), "episodes": int(len(starts)), "max_cmd_diff": worst,
            "real_goal_median_m": float(np.median(np.hypot(real[:, 0], real[:, 1]))) if len(real) else 0.0,
            "policy_goal_median_m": float(np.median(np.hypot(new[:, 0], new[:, 1]))) if len(new) else 0.0}


def relabel_eval(rollouts: Path, eval_dir: Path, tol: float = 1e-4) -> list[dict]:
    """The shards of `rollouts` that one rollout eval run wrote (those with telemetry in `eval_dir`)."""
    stems = sorted(p.name[: -len(".telemetry.jsonl")] for p in Path(eval_dir).glob("*.telemetry.jsonl"))
    if not stems:
        raise RelabelError(f"{eval_dir}: no telemetry files")
    missing = [s for s in stems if not (Path(rollouts) / s / "meta.json").exists()]
    if missing:
        raise RelabelError(f"{rollouts}: no shard for {missing[:3]} (telemetry in {eval_dir})")
    return [relabel_shard(Path(rollouts) / s, eval_dir, tol) for s in stems]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rollouts", required=True, help="a DAgger iteration's rollouts/ folder")
    ap.add_argument("--evals", action="append", required=True,
                    help="a rollout eval folder (rollout_eval_j) whose shards to relabel; repeatable")
    a = ap.parse_args(argv)
    try:
        rows = [r for d in a.evals for r in relabel_eval(Path(a.rollouts), Path(d))]
    except RelabelError as e:
        raise SystemExit(f"route_goals: {e}")
    n = sum(r["frames"] for r in rows)
    print(f"{len(rows)} shards, {n} frames: goal input = the policy's subgoal; the shards' median goal distance, "
          f"median over shards: {np.median([r['real_goal_median_m'] for r in rows]):.2f} m recorded -> "
          f"{np.median([r['policy_goal_median_m'] for r in rows]):.2f} m fed")


if __name__ == "__main__":
    main()
