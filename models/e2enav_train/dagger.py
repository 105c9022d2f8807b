"""DAgger (Ross, Gordon & Bagnell, AISTATS 2011) through the real processes, one iteration per call.

    cd models
    python -m e2enav_train.dagger --model cnn_lstm --iteration 1

Iteration k (β_k from BETAS: 1 → 0.5 → 0.25 → 0.1 → 0; iteration 0 is the demonstrations, β = 1):

1. **Roll out** the previous model (iteration 1: the shipped ``models/<model>.json``) with its guards
   off, through ``e2enav run`` + ``sim_bridge serve`` in lockstep on the train worlds
   (``e2enav eval --worlds train --dagger-beta β_k --dagger-out …``): each step the simulator
   executes the expert's command with probability β_k, else the policy's, and writes the state
   labelled with the expert's command in that state. ``--guarded-rollout-worlds`` adds rollouts
   with the guards on: they stop the policy short of a collision and the episode goes on.
2. **Aggregate**: the demonstrations (``--data``/train) plus the rollouts of iterations 1..k.
3. **Fine-tune** from the previous model (weights and normalisation imported from its ONNX export,
   ``onnx_import.py``), early stopping on eval1 (the tune world ``eval1``'s demonstrations),
   ReduceLROnPlateau.
4. **Export** to ``<work>/iter_k/model/`` and **evaluate** in closed loop on the tune worlds, guards
   off and on (``e2enav eval --worlds tune``), plus the offline figures on eval1 (validation MSE,
   hard-manoeuvre ω RMSE for |ω_expert| ≥ 0.8 rad/s, start-up ω RMSE for step < 8).

Data, checkpoints and models go under ``--work`` (default ``../data/dagger/<model>``, gitignored);
the iteration's metrics, training log and eval tables are written to
``dagger/<model>/iter_k/`` in this folder (committed). Re-running an iteration reuses the
rollouts it finds (``--fresh`` redoes them); training resumes from its ``last.pt``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .common import cpu_has_fast_bf16, repo_relative, repo_relative_text

HERE = Path(__file__).resolve().parent.parent  # models/
REPO = HERE.parent
BETAS = (1.0, 0.5, 0.25, 0.1, 0.0)
DEFAULT_LR = {"cnn": 3e-4, "cnn_lstm": 1e-4}


def beta_for(k: int) -> float:
    return BETAS[min(k, len(BETAS) - 1)]


def default_rollout_worlds(rollout_worlds: list[str] | None, task_worlds: list[str]) -> list[str]:
    """The guards-off rollout specs: as given, or `train` when neither kind is given."""
    if rollout_worlds:
        return list(rollout_worlds)
    return [] if task_worlds else ["train"]


def rollout_runs(rollout_worlds: list[str] | None, task_worlds: list[str], guarded_worlds: list[str],
                 random_episodes: bool) -> list[tuple[str, str, bool, str]]:
    """Each rollout run as (spec, guards, random episodes, kind): the guards-off ones ("rollout"),
    the fixed-task ones ("task": guards off, never random), then the guarded ones ("guarded").
    Run j writes its eval files to rollout_eval_j."""
    return ([(w, "off", random_episodes, "rollout") for w in default_rollout_worlds(rollout_worlds, task_worlds)]
            + [(w, "off", False, "task") for w in task_worlds]
            + [(w, "on", random_episodes, "guarded") for w in guarded_worlds])


def binary(name: str) -> Path:
    env = os.environ.get(f"E2ENAV_{name.upper()}_BIN")
    p = Path(env) if env else REPO / "target" / "release" / name
    if not p.exists():
        raise SystemExit(f"{p} not found: run `cargo build --release --workspace` (or set E2ENAV_{name.upper()}_BIN)")
    return p


def set_string_key(text: str, key: str, value: str) -> str:
    """config/runtime.toml's one `key = "..."` line (a whole key: `startup` is not `startup_cnn_model`)
    set to `value`, its comment kept."""
    text, n = re.subn(rf'(?m)^{key}\s*=\s*"[^"]*"', f'{key} = "{value}"', text)
    if n != 1:
        raise SystemExit(f"config/runtime.toml: expected one `{key} = ...` line, found {n}")
    return text


def write_runtime_config(dst: Path, model: str, model_json: Path, startup: str | None = None):
    """config/runtime.toml with its model paths made absolute and `model`'s replaced; `startup`
    (None: the shipped one) replaces `policy.startup`."""
    text = (REPO / "config" / "runtime.toml").read_text()
    models_dir = (REPO / "models").resolve()
    text = text.replace('"../models/', f'"{models_dir}/')
    text = set_string_key(text, "cnn_model" if model == "cnn" else "cnn_lstm_model", str(model_json.resolve()))
    if startup is not None:
        text = set_string_key(text, "startup", startup)
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_text(text)


def dagger_lr_patience(patience: int) -> int:
    """The fine-tune's ReduceLROnPlateau patience: the rate drops one epoch before early stopping
    would end the run, so the lowered rate gets its epoch (before stop 42 this passed 1 with the
    default --patience 2, and the drop came only when the run had already stopped)."""
    return max(patience - 2, 0)


def run(cmd: list, log: Path):
    print("$", " ".join(str(c) for c in cmd), flush=True)
    t0 = time.time()
    with open(log, "a") as f:
        f.write("$ " + " ".join(str(c) for c in cmd) + "\n")
        f.flush()
        r = subprocess.run([str(c) for c in cmd], stdout=f, stderr=subprocess.STDOUT, cwd=HERE)
    if r.returncode != 0:
        raise SystemExit(f"failed ({r.returncode}) after {time.time() - t0:.0f}s: see {log}")
    return time.time() - t0


def eval_cells(eval_json: Path) -> list[dict]:
    keep = ("policy", "guards", "world", "episodes", "success_rate", "collision_rate", "timeout_rate",
            "no_progress_rate", "spl", "spun_at_goal", "startup_errors", "startup_mean_w_error")
    return [{k: m[k] for k in keep} for m in json.loads(eval_json.read_text())]


def record_eval(src: Path, dst: Path) -> int:
    """Write `e2enav eval --json` output `src` as the committed record `dst`, losslessly smaller:
    compact JSON, and a merged ``family(N)`` cell without its ``rows`` when they are exactly its
    worlds' rows in order (``"rows_from": "worlds"`` says so; the per-world cells keep theirs).
    About a third of the pretty-printed file. Returns the bytes written."""
    cells = json.loads(Path(src).read_text())
    by_world = {(c["policy"], c["guards"], c["world"]): c for c in cells if c.get("worlds") == [c["world"]]}
    out = []
    for c in cells:
        parts = [by_world.get((c["policy"], c["guards"], w)) for w in c.get("worlds", [])]
        if len(parts) > 1 and all(parts) and "rows" in c and c["rows"] == [r for p in parts for r in p.get("rows", [])]:
            c = {k: v for k, v in c.items() if k != "rows"} | {"rows_from": "worlds"}
        out.append(c)
    text = json.dumps(out, separators=(",", ":"))
    Path(dst).write_text(text)
    return len(text)


def offline_metrics(model_json: Path, data_root: Path) -> dict:
    """Validation MSE (normalised, eval1, deployment semantics), ω RMSE on hard manoeuvres and start-up frames."""
    import torch

    from .data import load_split, prepare
    from .nets import SEQ_LEN
    from .onnx_import import import_model
    from .predict import predict_torch

    model, stats, meta = import_model(model_json)
    s = load_split(data_root, "eval1")
    p = prepare(s, stats)
    pred = predict_torch(model, p, 1024, torch.device("cpu"))
    se = (pred - p.target) ** 2
    w_pred = pred[:, 1] * stats["cmd_std"][1] + stats["cmd_mean"][1]
    w_true = s.cmd[:, 1]
    hard = np.abs(w_true) >= 0.8
    start = s.step < SEQ_LEN
    rmse = lambda m: float(np.sqrt(np.mean((w_pred[m] - w_true[m]) ** 2))) if m.any() else None
    return {"val_mse": float(se.mean()), "val_mse_v": float(se[:, 0].mean()), "val_mse_w": float(se[:, 1].mean()),
            "hard_w_rmse": rmse(hard), "hard_frames": int(hard.sum()), "startup_w_rmse": rmse(start),
            "startup_frames": int(start.sum()), "frames": int(s.n)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", choices=["cnn", "cnn_lstm"], required=True)
    ap.add_argument("--iteration", type=int, required=True, help="k ≥ 1")
    ap.add_argument("--beta", type=float, default=None, help="override β_k")
    ap.add_argument("--data", default=str(REPO / "data" / "default"), help="demonstrations (train/ eval1/)")
    ap.add_argument("--report", default=None, help="committed metrics dir (default dagger/<model>/iter_k here)")
    ap.add_argument("--work", default=None, help="default ../data/dagger/<model>")
    ap.add_argument("--episodes", type=int, default=150, help="rollout episodes per train world")
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--patience", type=int, default=2)
    ap.add_argument("--lr", type=float, default=None)
    ap.add_argument("--batch", type=int, default=512)
    ap.add_argument("--tune-episodes", type=int, default=250, help="closed-loop episodes per tune world")
    ap.add_argument("--skip-eval", action="store_true")
    ap.add_argument("--rollout-worlds", action="append", default=None, metavar="SPEC",
                    help="worlds for the rollouts, WORLDS[@EPISODES]: an `e2enav eval --worlds` value (names, a role) "
                         "or a directory of world files (e.g. generated BARN-like train worlds); default `train` with "
                         "--episodes; repeatable, each its own rollout run")
    ap.add_argument("--guarded-rollout-worlds", action="append", default=[], metavar="SPEC",
                    help="more rollouts, same syntax, with the previous model's guards on (SafeDAgger-like: the guards "
                         "stop it short of a collision and the episode goes on, so the states just before a collision, "
                         "which a guards-off rollout visits once and ends on, are visited and labelled many times)")
    ap.add_argument("--random-episodes", action="store_true",
                    help="rollouts draw random short-goal episodes even in worlds with fixed tasks (BARN-like)")
    ap.add_argument("--distinct-world-episodes", action="store_true",
                    help="the random-episode rollouts of each world draw their own starts and goals (`e2enav eval "
                         "--distinct-world-episodes`); without it generated worlds of one size (BARN-like) all get "
                         "the same ones from the iteration's seed (iteration 6: 5 distinct tasks in 300 episodes)")
    ap.add_argument("--task-rollout-worlds", action="append", default=[], metavar="SPEC",
                    help="more guards-off rollouts, same syntax, on the worlds' own fixed tasks whatever "
                         "--random-episodes says (BARN-like: start at rest, the goal 10 m on through the field; the "
                         "random short-goal episodes there are the same few in every world unless "
                         "--distinct-world-episodes, and with iteration 5's seed all stayed in the open ends)")
    ap.add_argument("--task-goal-input", choices=["recorded", "subgoal"], default="subgoal",
                    help="the goal input of the --task-rollout-worlds frames: the route layer's subgoal the policy "
                         "saw (from the runtime's telemetry, route_goals.py; needs --route) or the recorded real goal")
    ap.add_argument("--label-goal", choices=["real", "policy"], default="real",
                    help="the goal the expert's labels steer to: the episode's (real), or the one the runtime fed its "
                         "policy on each step (policy: the route layer's subgoal, read by the simulator from "
                         "<ns>/policy_goal and written as the frame's goal input; needs --route)")
    ap.add_argument("--extra-demos", action="append", default=[], metavar="SPLIT_DIR",
                    help="more demonstrations (e.g. `sim_bridge collect --worlds …` on BARN-like train worlds), "
                         "aggregated from this iteration on")
    ap.add_argument("--history-dropout", type=float, default=0.0, help="CNN-LSTM: train.py --history-dropout")
    ap.add_argument("--startup", choices=["cnn_fallback", "repeat_first"], default=None,
                    help="CNN-LSTM: `policy.startup` of the rollouts and of the new model's evaluation (default: the "
                         "shipped config's); repeat_first lets the CNN-LSTM drive its own first 7 ticks, so its "
                         "rollouts hold the start-up states it makes (under cnn_fallback the CNN drives them)")
    ap.add_argument("--bf16", choices=["auto", "on", "off"], default="auto",
                    help="train.py --bf16: auto = where the CPU has AMX or AVX512-BF16 (elsewhere bf16 is emulated, "
                         "far slower than fp32), or on a CUDA device")
    ap.add_argument("--near-weight", type=float, default=1.0, help="train.py --near-weight (near-obstacle frames' loss weight)")
    ap.add_argument("--startup-weight", type=float, default=1.0, help="train.py --startup-weight (an episode's first 8 frames' loss weight)")
    ap.add_argument("--close-weight", type=float, default=1.0, help="train.py --close-weight (loss weight of frames with a return closer than --close-range)")
    ap.add_argument("--close-range", type=float, default=0.2, help="train.py --close-range (metres)")
    ap.add_argument("--v-expectile", type=float, default=0.5, help="train.py --v-expectile (v's expectile level near obstacles; 0.5 = squared error)")
    ap.add_argument("--v-expectile-range", type=float, default=math.inf, help="train.py --v-expectile-range (metres; inf = every frame)")
    ap.add_argument("--mirror", type=float, default=0.0, help="train.py --mirror (left-right mirror augmentation probability)")
    ap.add_argument("--velocity-input", action="store_true",
                    help="CNN: train.py --velocity-input (the measured (v, ω) as a third input; every part of the "
                         "aggregate needs velocity.npy)")
    ap.add_argument("--freeze-extractor", action="store_true",
                    help="CNN-LSTM: train.py --freeze-extractor (the previous model's extractor kept, its head trained on cached features)")
    ap.add_argument("--features-from", default=None, metavar="DIR",
                    help="with --freeze-extractor: train.py --features-from (an earlier iteration's train folder, "
                         "whose cached features cover a prefix of this aggregate)")
    ap.add_argument("--route", action="store_true",
                    help="roll out and evaluate with the route layer (the shipped config's default); without it "
                         "`--no-route`: the policy gets the real goal, as in iterations 1-6")
    ap.add_argument("--max-batches", type=int, default=None, help="smoke runs: cap batches per epoch")
    ap.add_argument("--max-frames", type=int, default=None, help="smoke runs: cap demonstration frames")
    ap.add_argument("--fresh", action="store_true", help="redo this iteration's rollouts")
    ap.add_argument("--rollouts-only", action="store_true",
                    help="stop after the rollouts (and their relabelling): a later iteration aggregates them")
    ap.add_argument("--previous", default=None, metavar="MODEL_JSON",
                    help="roll out and fine-tune from this model instead of iteration k-1's "
                         "(e.g. the best earlier iteration on the tune worlds); recorded in metrics.json")
    a = ap.parse_args(argv)
    k = a.iteration
    if a.startup is not None and a.model != "cnn_lstm":
        ap.error("--startup: only the CNN-LSTM has a start-up strategy")
    if k < 1:
        ap.error("--iteration starts at 1 (iteration 0 is the demonstrations)")
    beta = beta_for(k) if a.beta is None else a.beta
    work = Path(a.work).resolve() if a.work else REPO / "data" / "dagger" / a.model
    it = work / f"iter_{k}"
    report_dir = Path(a.report) if a.report else HERE / "dagger" / a.model / f"iter_{k}"
    it.mkdir(parents=True, exist_ok=True)
    report_dir.mkdir(parents=True, exist_ok=True)
    log = it / "dagger.log"
    if a.previous:
        prev = Path(a.previous).resolve()
    else:
        prev = HERE / f"{a.model}.json" if k == 1 else work / f"iter_{k - 1}" / "model" / f"{a.model}.json"
    if not prev.exists():
        raise SystemExit(f"{prev} not found: run iteration {k - 1} first")
    e2enav = binary("e2enav")
    route_flag = "--route" if a.route else "--no-route"
    if a.label_goal == "policy" and not a.route:
        raise SystemExit("--label-goal policy needs --route (without the route layer the policy's goal is the real goal)")
    timings = {}

    # 1. roll out the previous model
    cfg_prev = it / "runtime_prev.toml"
    write_runtime_config(cfg_prev, a.model, prev, a.startup)
    rollouts = it / "rollouts"
    runs = rollout_runs(a.rollout_worlds, a.task_rollout_worlds, a.guarded_rollout_worlds, a.random_episodes)
    if a.fresh and rollouts.exists():
        shutil.rmtree(rollouts)
    if not any(rollouts.glob("*/meta.json")):
        t = 0.0
        for j, (spec, guards, random_episodes, _) in enumerate(runs):
            worlds, _, n = spec.partition("@")
            n = int(n) if n else a.episodes
            d = REPO / "config" / "worlds"
            if Path(worlds).is_dir():
                d = Path(worlds).resolve()
                worlds = ",".join(sorted(p.stem for p in d.glob("*.toml")))
            cmd = [e2enav, "eval", "--config", cfg_prev, "--worlds-dir", d, "--policies", a.model, "--guards", guards,
                   "--worlds", worlds, "--episodes", n, "--seed", 100 + k, "--parallel", 2,
                   "--dagger-beta", beta, "--dagger-out", rollouts, "--out", it / f"rollout_eval_{j}", route_flag]
            if random_episodes:
                cmd.append("--random-episodes")
                if a.distinct_world_episodes:
                    cmd.append("--distinct-world-episodes")
            if a.label_goal == "policy":
                cmd += ["--dagger-label-goal", "policy"]
            t += run(cmd, log)
        timings["rollout_s"] = t
    # With --label-goal policy the simulator already wrote the policy's goal as the goal input.
    if a.task_rollout_worlds and a.task_goal_input == "subgoal" and a.label_goal == "real":
        if not a.route:
            raise SystemExit("--task-goal-input subgoal needs --route (without the route layer the policy sees the real goal)")
        from .route_goals import RelabelError, relabel_eval
        for j, (spec, _, _, kind) in enumerate(runs):
            if kind == "task":
                try:
                    rows = relabel_eval(rollouts, it / f"rollout_eval_{j}")
                except RelabelError as e:
                    raise SystemExit(f"--task-goal-input subgoal: {e}")
                print(f"{spec}: {len(rows)} shards, {sum(r['frames'] for r in rows)} frames with the subgoal as goal input", flush=True)
    demos = it / "demos"
    demos.mkdir(exist_ok=True)
    for d in a.extra_demos:
        link = demos / Path(d).resolve().parent.name
        if not link.exists():
            link.symlink_to(Path(d).resolve(), target_is_directory=True)
    shards = sorted(p.parent for p in rollouts.glob("*/meta.json"))
    roll_meta = [json.loads((d / "meta.json").read_text()) for d in shards]
    specs = [spec for spec, _, _, _ in runs]
    # --episodes applies only to the specs without their own @N; None when every spec has one
    rollout = {"beta": beta, "episodes_per_world": a.episodes if any("@" not in w for w in specs) else None, "seed": 100 + k,
               "worlds": [repo_relative_text(w) for w in default_rollout_worlds(a.rollout_worlds, a.task_rollout_worlds)],
               "task_worlds": [repo_relative_text(w) for w in a.task_rollout_worlds],
               "task_goal_input": a.task_goal_input if a.task_rollout_worlds and a.label_goal == "real" else None,
               "label_goal": a.label_goal,
               "policy_goal_labels": sum(m["dagger"].get("policy_goal_labels", 0) for m in roll_meta),
               "fallback_no_policy_goal": sum(m["dagger"].get("fallback_no_policy_goal", 0) for m in roll_meta),
               "fallback_unreachable": sum(m["dagger"].get("fallback_unreachable", 0) for m in roll_meta),
               "guarded_worlds": [repo_relative_text(w) for w in a.guarded_rollout_worlds], "random_episodes": a.random_episodes,
               "distinct_world_episodes": a.distinct_world_episodes,
               "extra_demos": [repo_relative(d) for d in a.extra_demos], "history_dropout": a.history_dropout,
               "startup": a.startup,
               "frames": sum(m["frames"] for m in roll_meta), "episodes": sum(m["episodes"] for m in roll_meta),
               "learner_steps": sum(m["dagger"]["learner_steps"] for m in roll_meta),
               "expert_steps": sum(m["dagger"]["expert_steps"] for m in roll_meta),
               "episode_success": sum(m["dagger"]["episode_success"] for m in roll_meta)}
    print(f"rollouts: {rollout}", flush=True)
    if a.rollouts_only:
        return

    # 2.–3. aggregate and fine-tune
    extra = []
    for j in range(1, k + 1):
        extra += sorted(p.parent for p in (work / f"iter_{j}" / "demos").glob("*/meta.json"))
        extra += sorted(p.parent for p in (work / f"iter_{j}" / "rollouts").glob("*/meta.json"))
    # Extra demonstrations linked by several iterations count once (iteration 3 of the CNN-LSTM
    # had the BARN-like demonstrations twice before this).
    first = {}
    for d in extra:
        first.setdefault(d.resolve(), d)
    extra = list(first.values())
    train_dir = it / "train"
    lr = a.lr if a.lr is not None else DEFAULT_LR[a.model]
    cmd = [sys.executable, "-m", "e2enav_train.train", "--model", a.model, "--data", a.data, "--out", train_dir,
           "--init-from", prev, "--epochs", a.epochs, "--patience", a.patience, "--lr-patience", dagger_lr_patience(a.patience),
           "--lr", lr, "--batch", a.batch, "--balance", "omega", "--near-weight", a.near_weight,
           "--startup-weight", a.startup_weight, "--close-weight", a.close_weight, "--close-range", a.close_range,
           "--mirror", a.mirror, "--v-expectile", a.v_expectile, "--v-expectile-range", a.v_expectile_range,
           "--no-progress", "--resume"]
    import torch  # here, as in offline_metrics: the rollouts need no torch
    if a.bf16 == "on" or (a.bf16 == "auto" and (torch.cuda.is_available() or cpu_has_fast_bf16())):
        cmd.append("--bf16")
    if a.model == "cnn_lstm":
        cmd += ["--loss-steps", "last", "--history-dropout", a.history_dropout]
        if a.freeze_extractor:
            cmd += ["--freeze-extractor"]
            if a.features_from:
                cmd += ["--features-from", Path(a.features_from).resolve()]
    if a.velocity_input:
        cmd.append("--velocity-input")
    if a.max_batches:
        cmd += ["--max-batches", a.max_batches]
    if a.max_frames:
        cmd += ["--max-frames", a.max_frames]
    for d in extra:
        cmd += ["--extra-train", d]
    if not (train_dir / "summary.json").exists():
        timings["train_s"] = run(cmd, log)
    # 4. export + evaluate
    model_dir = it / "model"
    timings["export_s"] = run([sys.executable, "-m", "e2enav_train.export", "--ckpt", train_dir, "--out", model_dir,
                               "--fixtures", model_dir / "fixtures", "--data", a.data], log)
    new_json = model_dir / f"{a.model}.json"
    offline = offline_metrics(new_json, Path(a.data))
    prev_offline = offline_metrics(prev, Path(a.data))
    cells = []
    if not a.skip_eval:
        cfg_new = it / "runtime.toml"
        write_runtime_config(cfg_new, a.model, new_json, a.startup)
        out = it / "eval_tune"
        timings["eval_s"] = run([e2enav, "eval", "--config", cfg_new, "--worlds-dir", REPO / "config" / "worlds", "--policies", a.model, "--guards", "off,on",
                                 "--worlds", "tune", "--episodes", a.tune_episodes, "--seed", 1, "--parallel", 2,
                                 "--out", out, "--json", out / "eval.json", route_flag], log)
        cells = eval_cells(out / "eval.json")
        # the printed tables, for the record
        text = log.read_text()
        record_eval(out / "eval.json", report_dir / "eval_tune.json")
        (report_dir / "eval_tune.txt").write_text(repo_relative_text(text[text.rfind("$ "):], [e2enav, sys.executable]))
    summary = json.loads((train_dir / "summary.json").read_text())
    for f in ("log.json", "log.csv", "summary.json"):
        if (train_dir / f).exists():
            shutil.copy(train_dir / f, report_dir / f)
    result = {"model": a.model, "iteration": k, "beta": beta, "previous_model": str(prev.relative_to(REPO) if prev.is_relative_to(REPO) else prev),
              "route": a.route, "rollout": rollout, "aggregate_train_frames": summary.get("train_frames"),
              "training": {k2: summary.get(k2) for k2 in ("epochs", "best_epoch", "best_val_loss", "init_val", "wall_time_s", "lr", "loss_steps", "near_weight", "startup_weight", "close_weight", "close_range", "v_expectile", "v_expectile_range", "mirror", "bf16", "machine", "model_config")},
              "offline_eval1": offline, "offline_eval1_previous": prev_offline, "closed_loop_tune": cells, "timings_s": timings}
    (report_dir / "metrics.json").write_text(json.dumps(result, indent=1))
    print(json.dumps(result, indent=1), flush=True)
    print(f"model: {new_json}\nmetrics: {report_dir / 'metrics.json'}", flush=True)


if __name__ == "__main__":
    main()
