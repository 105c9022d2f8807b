"""Training curves and closed-loop figures of the DAgger iterations, from what each iteration
committed under ``models/dagger/<model>/iter_k/`` (``log.json``: train / eval1 loss per epoch;
``metrics.json``: the tune worlds' closed-loop cells).

    cd models
    python -m e2enav_train.dagger_plot --model cnn --use iter_5_mirror --out ../docs/dagger_cnn.png

``--use iter_<k>_<tag>`` draws that variant in place of iteration k (e.g. the shipped CNN is
iteration 5 trained with mirror augmentation, ``iter_5_mirror/``); its tick says the tag.

Left: the train and validation (eval1, the expert's own trajectories) loss of every epoch, the
iterations one after another (dotted lines between them; the marker before an iteration is the
model it started from, measured on eval1 before fine-tuning). Right: closed-loop success and
collision rate on the tune family (eval1 + eval2, 500 episodes per cell), guards off and on.
"""
from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent  # models/


def load_iterations(model: str, root: Path, use: tuple[str, ...] = ()) -> list[dict]:
    """[{k, tag, log, metrics}] for every iteration k with both files, in order. Only `iter_<k>/`: a
    variant of an iteration beside it (e.g. `iter_5_near3/`, another training setting on the same
    rollouts) is a candidate of its own, not a further iteration, unless `use` names it: then it
    stands in for iteration k (the line of models that was shipped)."""
    dirs = {int(d.name.split("_")[1]): d for d in (root / model).glob("iter_*") if re.fullmatch(r"iter_\d+", d.name)}
    tags = {}
    for name in use:
        m = re.fullmatch(r"iter_(\d+)_(\w+)", name)
        if not m:
            raise SystemExit(f"--use {name}: expected a variant directory name iter_<k>_<tag>")
        if not (root / model / name).is_dir():
            raise SystemExit(f"--use {name}: no directory {root / model / name}")
        dirs[int(m.group(1))] = root / model / name
        tags[int(m.group(1))] = m.group(2)
    its = []
    for k in sorted(dirs):
        d = dirs[k]
        log, met = d / "log.json", d / "metrics.json"
        if log.exists() and met.exists():
            its.append({"k": k, "tag": tags.get(k, ""),
                        "log": json.loads(log.read_text()), "metrics": json.loads(met.read_text())})
        elif d.name in use:
            raise SystemExit(f"--use {d.name}: {d} lacks log.json or metrics.json")
    if not its:
        raise SystemExit(f"{root / model}: no iter_k/ with log.json and metrics.json")
    return its


def family_cell(metrics: dict, guards: bool) -> dict:
    cells = [c for c in metrics["closed_loop_tune"] if c["world"].startswith("family") and c["guards"] == guards]
    if len(cells) != 1:
        raise SystemExit(f"iteration {metrics['iteration']}: expected one tune-family cell with guards "
                         f"{'on' if guards else 'off'}, found {len(cells)}")
    return cells[0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", choices=["cnn", "cnn_lstm"], required=True)
    ap.add_argument("--root", default=str(HERE / "dagger"), help="the committed per-iteration records")
    ap.add_argument("--out", required=True, help="PNG to write")
    ap.add_argument("--use", action="append", default=[], metavar="iter_<k>_<tag>",
                    help="draw this variant directory in place of iteration k (repeatable)")
    a = ap.parse_args(argv)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    its = load_iterations(a.model, Path(a.root), tuple(a.use))
    fig, (ax_l, ax_c) = plt.subplots(1, 2, figsize=(12, 4.5))
    x = 0
    for it in its:
        init = (it["metrics"].get("training") or {}).get("init_val") or {}
        if "val_loss" in init:
            ax_l.plot([x + 0.5], [init["val_loss"]], "k^", ms=5, label="eval1 before fine-tuning" if it is its[0] else None)
        xs = [x + e["epoch"] for e in it["log"]]
        ax_l.plot(xs, [e["train_loss"] for e in it["log"]], "C0o-", label="train (aggregate, ω-balanced)" if it is its[0] else None)
        ax_l.plot(xs, [e["val_loss"] for e in it["log"]], "C1s-", label="val (eval1)" if it is its[0] else None)
        x = xs[-1]
        ax_l.axvline(x + 0.5, color="0.7", ls=":")
    ax_l.set_xlabel("epoch (iterations 1.. one after another)")
    ax_l.set_ylabel("loss (normalised MSE)")
    ax_l.set_title(f"{a.model}: DAgger training curves")
    ax_l.legend(fontsize=8)

    ks = [it["k"] for it in its]
    ax_r = ax_c.twinx()
    for guards, style in ((False, "--"), (True, "-")):
        cells = [family_cell(it["metrics"], guards) for it in its]
        g = "on" if guards else "off"
        ax_c.plot(ks, [c["success_rate"] for c in cells], "C2" + style + "o", label=f"success, guards {g} (left)")
        ax_r.plot(ks, [c["collision_rate"] for c in cells], "C3" + style + "x", label=f"collision, guards {g} (right)")
    ax_c.set_xticks(ks)
    # Iterations evaluated with the route layer on (dagger.py --route; iterations before it ran
    # without) are not comparable with the others point for point: say so on the axis.
    ax_c.set_xticklabels(["\n".join([str(k)] + ([it["tag"]] if it["tag"] else []) + (["route on"] if it["metrics"].get("route") else []))
                          for k, it in zip(ks, its)])
    ax_c.set_xlabel("DAgger iteration")
    ax_c.set_ylabel("success rate (tune family, 500 episodes per cell)")
    ax_r.set_ylabel("collision rate")
    lo = min(l.get_ydata().min() for l in ax_c.get_lines())
    ax_c.set_ylim(min(0.9, lo - 0.01), 1.0)
    ax_r.set_ylim(0, max(0.05, max(l.get_ydata().max() for l in ax_r.get_lines()) * 1.2))
    ax_c.set_title(f"{a.model}: closed loop on the tune worlds")
    ax_c.grid(alpha=0.3)
    h1, l1 = ax_c.get_legend_handles_labels()
    h2, l2 = ax_r.get_legend_handles_labels()
    ax_c.legend(h1 + h2, l1 + l2, fontsize=8, loc="center right")
    fig.tight_layout()
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"wrote {out} ({len(its)} iterations)")


if __name__ == "__main__":
    main()
