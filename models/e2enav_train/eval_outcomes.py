"""Per-world outcomes of an `e2enav eval` run, compared with other runs, and the guards-off
traces near obstacles (the policy's command against the expert's label in the same state).

    python -m e2enav_train.eval_outcomes RUN [--against BASE ...] [--near 0.15]

RUN and each BASE: an eval output folder (its `*.episodes.jsonl`) or a committed eval table
(a `.txt` of the eval's printed per-world rows, e.g. `dagger/cnn_lstm/iter_6_task/barn_tune300.txt`).
For each guards setting it prints the outcome counts and, against each BASE, the worlds fixed
and lost on the episodes both have (one episode per world, as the BARN-like runs have).
`--contacts WORLDS_DIR`: where RUN's guards-off collisions hit (the struck cylinder's bearing from
the heading, the last step's command against the expert's label).
`--route`: the route layer's churn in RUN's guarded episodes, successes against the rest: plans per
tick and how many came early (sooner than the replan period after the previous: the path was
found blocked, or a stall), subgoal jumps (> 0.3 m between ticks) and how many landed behind the
robot, the ticks whose subgoal lay more than 1.2 rad off the heading, and full turns driven.
`--near M`: over RUN's guards-off traces, the steps whose closest return is under M metres —
mean v of the policy and of the expert's label, the share of stops (v < 0.05 m/s), and on the
steps where the expert turns (|ω| > 0.3 rad/s) the share where the policy turns the same way.
"""
from __future__ import annotations

import argparse
import json
import re
from collections import Counter
from pathlib import Path

from .jsonl import read_jsonl

STEM = re.compile(r"^(?P<policy>cnn_lstm|cnn|expert)_(?P<guards>raw|guarded)_(?P<world>.+)$")


class OutcomeError(Exception):
    pass


def _jsonl(p: Path) -> list[dict]:
    return read_jsonl(p, OutcomeError)


def from_dir(d: Path) -> dict[tuple[str, str, int], str]:
    """(guards 'off'/'on', world, episode index) → outcome, from an eval folder."""
    out = {}
    files = sorted(d.glob("*.episodes.jsonl"))
    if not files:
        raise OutcomeError(f"{d}: no *.episodes.jsonl (not an eval output folder?)")
    for p in files:
        m = STEM.match(p.name[: -len(".episodes.jsonl")])
        if not m:
            continue
        guards = "off" if m["guards"] == "raw" else "on"
        for k, r in enumerate(_jsonl(p)):
            if "outcome" not in r:
                raise OutcomeError(f"{p}: line {k + 1} has no `outcome`")
            out[(guards, m["world"], k)] = r["outcome"]
    return out


def from_table(p: Path) -> dict[tuple[str, str, int], str]:
    """The same from an eval's printed table: the first row per (guards, world) with one episode
    (`policy guards world eps success collide timeout …`; later tables repeat the worlds)."""
    out = {}
    try:
        lines = p.read_text().splitlines()
    except OSError as e:
        raise OutcomeError(f"{p}: {e}") from e
    for line in lines:
        f = line.split()
        if len(f) < 7 or f[1] not in ("on", "off") or f[3] != "1":
            continue
        key = (f[1], f[2], 0)
        if key in out:
            continue
        try:
            success, collision = float(f[4]), float(f[5])
        except ValueError:
            continue
        out[key] = "success" if success == 1.0 else ("collision" if collision == 1.0 else "timeout")
    if not out:
        raise OutcomeError(f"{p}: no one-episode rows (policy guards world 1 success collide timeout …)")
    return out


def load(x: str | Path) -> dict[tuple[str, str, int], str]:
    x = Path(x)
    return from_table(x) if x.suffix == ".txt" else from_dir(x)


def counts(run: dict) -> dict[str, Counter]:
    c: dict[str, Counter] = {}
    for (guards, _, _), outcome in run.items():
        c.setdefault(guards, Counter())[outcome] += 1
    return c


def compare(run: dict, base: dict, guards: str) -> dict:
    """Successes of both on their common episodes, and the worlds fixed / lost by `run`."""
    common = [k for k in run if k[0] == guards and k in base]
    won = lambda d, k: d[k] == "success"
    return {"common": len(common), "run": sum(won(run, k) for k in common), "base": sum(won(base, k) for k in common),
            "fixed": sorted(k[1] for k in common if won(run, k) and not won(base, k)),
            "lost": sorted(k[1] for k in common if won(base, k) and not won(run, k))}


def near_stats(d: Path, closer_than: float = 0.15) -> dict:
    """Guards-off trace steps with the closest return under `closer_than` (m)."""
    n = stops_p = stops_e = turns = agree = 0
    sum_v = sum_ve = 0.0
    for p in sorted(Path(d).glob("*_raw_*.trace.jsonl")):
        for t in _jsonl(p):
            mr, v, ve = t.get("min_range"), t.get("v"), t.get("v_expert")
            if mr is None or v is None or ve is None or mr >= closer_than:
                continue
            n += 1
            sum_v += v
            sum_ve += ve
            stops_p += v < 0.05
            stops_e += ve < 0.05
            if abs(t["w_expert"]) > 0.3:
                turns += 1
                agree += (t["w"] > 0) == (t["w_expert"] > 0)
    div = lambda a, b: a / b if b else None
    return {"steps": n, "mean_v_policy": div(sum_v, n), "mean_v_expert": div(sum_ve, n), "stops_policy": div(stops_p, n),
            "stops_expert": div(stops_e, n), "turn_steps": turns, "turn_agreement": div(agree, turns)}


def _circles(world_file: Path) -> list[tuple[float, float, float]]:
    import tomllib
    try:
        w = tomllib.loads(world_file.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise OutcomeError(f"{world_file}: {e}") from e
    return [(c["center"][0], c["center"][1], c["radius"]) for c in w.get("circle", [])]


def contact_stats(d: Path, worlds_dir: Path, footprint_m: float = 0.105) -> dict:
    """Where the guards-off collisions of `d` hit: for each episode that ended in a collision,
    its last trace step (pose, the executed command, the expert's label in that state) and the
    cylinder (a world's `[[circle]]`) whose surface is nearest the robot. Bearing = the
    cylinder's direction relative to the heading (0 = dead ahead). Contacts not at a cylinder
    (nearest surface further than the footprint + 5 cm: a wall, or a world without circles)
    are counted apart."""
    import math
    bearings, v, w, w_exp, same_sign, into = [], [], [], [], 0, 0
    elsewhere = 0
    for p in sorted(Path(d).glob("*_raw_*.episodes.jsonl")):
        m = STEM.match(p.name[: -len(".episodes.jsonl")])
        if not m:
            continue
        eps = _jsonl(p)
        hit = [k for k, e in enumerate(eps) if e.get("outcome") == "collision"]
        if not hit:
            continue
        trace = _jsonl(p.with_name(p.name.replace(".episodes.jsonl", ".trace.jsonl")))
        circles = _circles(Path(worlds_dir) / f"{m['world']}.toml")
        for k in hit:
            steps = [t for t in trace if t.get("episode", 0) == k]
            if not steps:
                raise OutcomeError(f"{p}: episode {k} ended in a collision but its trace has no steps")
            t = steps[-1]
            gap, c = min(((math.hypot(cx - t["x"], cy - t["y"]) - r, (cx, cy)) for cx, cy, r in circles), default=(math.inf, None))
            if gap > footprint_m + 0.05:
                elsewhere += 1
                continue
            b = math.atan2(c[1] - t["y"], c[0] - t["x"]) - t["theta"]
            b = (b + math.pi) % (2 * math.pi) - math.pi
            bearings.append(abs(math.degrees(b)))
            v.append(t["v"]); w.append(t["w"]); w_exp.append(t["w_expert"])
            same_sign += (t["w"] > 0) == (t["w_expert"] > 0)
            into += (t["w"] > 0) == (b > 0)
    n = len(bearings)
    div = lambda a: a / n if n else None
    sector = lambda lo, hi: sum(lo <= x < hi for x in bearings)
    return {"contacts": n, "not_at_a_cylinder": elsewhere,
            "bearing_deg": {"0-30": sector(0, 30), "30-60": sector(30, 60), "60-120": sector(60, 120), "120-180": sector(120, 181)},
            "median_bearing_deg": sorted(bearings)[n // 2] if n else None,
            "mean_v": div(sum(v)), "mean_abs_w_policy": div(sum(map(abs, w))), "mean_abs_w_expert": div(sum(map(abs, w_exp))),
            "turn_as_expert": div(same_sign), "turn_toward_cylinder": div(into)}


def route_stats(d: Path, period_ticks: int = 5, jump_m: float = 0.3) -> dict:
    """The route layer's churn in the guarded episodes of `d` (`*.telemetry.jsonl`,
    `*.plans.jsonl`, `*.trace.jsonl` beside each `*.episodes.jsonl`), summed over the episodes
    that succeeded and over the rest. A plan is early when it came fewer than `period_ticks`
    ticks after the one before (`replan_period_s` at 5 Hz: 1 s = 5 ticks); a jump is the
    subgoal moving more than `jump_m` between two ticks, behind when it then lies more than 90°
    off the heading; far-off ticks are policy ticks (a network drove) whose subgoal lay more than
    1.2 rad off the heading; turns are the driven heading change over 2π."""
    import math
    groups: dict[str, dict] = {}
    for p in sorted(Path(d).glob("*_guarded_*.episodes.jsonl")):
        stem = p.name[: -len(".episodes.jsonl")]
        eps = _jsonl(p)
        if len(eps) != 1:
            raise OutcomeError(f"{p}: {len(eps)} episodes; --route reads one-episode runs (a runtime per world)")
        side = "success" if eps[0].get("outcome") == "success" else "other"
        g = groups.setdefault(side, {"episodes": 0, "ticks": 0, "plans": 0, "early_plans": 0, "jumps": 0, "jumps_behind": 0, "far_off_ticks": 0, "policy_ticks": 0, "turns": 0.0})
        plans = [r["tick"] for r in _jsonl(p.with_name(stem + ".plans.jsonl"))]
        tel = [t for t in _jsonl(p.with_name(stem + ".telemetry.jsonl")) if t.get("goal_id", 0) > 0]
        trace = _jsonl(p.with_name(stem + ".trace.jsonl"))
        g["episodes"] += 1
        g["ticks"] += len(tel)
        g["plans"] += len(plans)
        g["early_plans"] += sum(b - a < period_ticks for a, b in zip(plans, plans[1:]))
        for a, b in zip(tel, tel[1:]):
            (ax, ay), (bx, by) = a["policy_goal_odom"][:2], b["policy_goal_odom"][:2]
            if math.hypot(bx - ax, by - ay) > jump_m:
                g["jumps"] += 1
                x, y = b["policy_goal"][:2]
                g["jumps_behind"] += abs(math.atan2(y, x)) > math.pi / 2
        for t in tel:
            if t.get("source", "none") != "none":  # a network drove (any of the runtime's sources)
                g["policy_ticks"] += 1
                x, y = t["policy_goal"][:2]
                g["far_off_ticks"] += abs(math.atan2(y, x)) > 1.2
        g["turns"] += sum(abs((b["theta"] - a["theta"] + math.pi) % (2 * math.pi) - math.pi) for a, b in zip(trace, trace[1:])) / (2 * math.pi)
    if not groups:
        raise OutcomeError(f"{d}: no guarded episodes (*_guarded_*.episodes.jsonl)")
    for g in groups.values():
        g["early_share"] = g["early_plans"] / g["plans"] if g["plans"] else None
        g["jumps_per_100_ticks"] = 100 * g["jumps"] / g["ticks"] if g["ticks"] else None
        g["far_off_share"] = g["far_off_ticks"] / g["policy_ticks"] if g["policy_ticks"] else None
        g["turns_per_episode"] = g["turns"] / g["episodes"]
    return groups


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run")
    ap.add_argument("--against", action="append", default=[], metavar="BASE")
    ap.add_argument("--near", type=float, default=None, metavar="M")
    ap.add_argument("--route", action="store_true", help="the route layer's churn in RUN's guarded episodes (route_stats)")
    ap.add_argument("--contacts", default=None, metavar="WORLDS_DIR",
                    help="where RUN's guards-off collisions hit: the last step against the nearest cylinder of each "
                         "world file in WORLDS_DIR (contact_stats)")
    a = ap.parse_args(argv)
    try:
        run = load(a.run)
        for guards, c in sorted(counts(run).items()):
            print(f"{a.run} guards {guards}: " + ", ".join(f"{k} {v}" for k, v in sorted(c.items())) + f" of {sum(c.values())}")
        for b in a.against:
            base = load(b)
            for guards in ("off", "on"):
                r = compare(run, base, guards)
                if r["common"]:
                    print(f"  against {b}, guards {guards}: {r['run']} vs {r['base']} of {r['common']}; fixed {len(r['fixed'])}, lost {len(r['lost'])}")
        if a.near is not None:
            print(json.dumps(near_stats(Path(a.run), a.near)))
        if a.route:
            print(json.dumps(route_stats(Path(a.run))))
        if a.contacts is not None:
            print(json.dumps(contact_stats(Path(a.run), Path(a.contacts))))
    except OutcomeError as e:
        raise SystemExit(f"eval_outcomes: {e}")


if __name__ == "__main__":
    main()
