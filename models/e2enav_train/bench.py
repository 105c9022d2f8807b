"""Training-step timing (the real Trainer.step) on a dataset, e.g.

    python -m e2enav_train.bench --model cnn --data ../data/synthetic_big --batch 512 --bf16 --steps 6

Prints wall and process-CPU seconds per step (first --warmup steps excluded). With other jobs on
the CPU, cpu_s / threads approximates the uncontended wall time."""
from __future__ import annotations

import sys
import time

import numpy as np

from .train import Trainer, epoch_order, parse_args


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    steps, warm = 6, 2
    for flag in ("--steps", "--warmup"):
        if flag in argv:
            i = argv.index(flag)
            v = int(argv[i + 1])
            del argv[i:i + 2]
            steps, warm = (v, warm) if flag == "--steps" else (steps, v)
    a = parse_args(argv + ["--out", "/tmp/e2enav_bench", "--no-progress"])
    t = Trainer(a)
    n_items = t.train.n if a.model == "cnn" else len(t.chunks)
    order = epoch_order(n_items, a.seed, 0)
    nb = t.n_batches()
    wall, cpu = [], []
    for i in range(warm + steps):
        w0, c0 = time.perf_counter(), time.process_time()
        t.step(order, i % nb)
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    w, c = np.array(wall[warm:]), np.array(cpu[warm:])
    print(f"{a.model} batch {a.batch} bf16={a.bf16} threads={a.threads}: wall {np.median(w):.3f} s/step "
          f"(min {w.min():.3f}), cpu {np.median(c):.3f} s/step -> ~{np.median(c) / a.threads:.3f} s uncontended")


if __name__ == "__main__":
    main()
