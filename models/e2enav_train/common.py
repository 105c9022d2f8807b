"""Small shared helpers: paths, seeding, checkpoints, git revision, JSON floats."""
from __future__ import annotations

import hashlib
import platform
import random
import subprocess
from pathlib import Path

import numpy as np
import torch

MODELS_DIR = Path(__file__).resolve().parent.parent  # <repo>/models
REPO_DIR = MODELS_DIR.parent


def repo_relative(p) -> str:
    """A path as committed files record it: relative to the repository root when inside it
    (no machine's absolute paths in tracked files), else unchanged."""
    q = Path(p).resolve()
    try:
        return str(q.relative_to(REPO_DIR))
    except ValueError:
        return str(p)


def repo_relative_text(text: str, binaries=()) -> str:
    """Command lines for the record: the checkout's absolute prefix dropped, binaries by name."""
    for b in binaries:
        text = text.replace(str(b), Path(b).name)
    return text.replace(str(REPO_DIR) + "/", "")


def set_threads(n: int = 2):
    torch.set_num_threads(n)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:
        pass


def seed_all(seed: int):
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def git_revision() -> str:
    try:
        r = subprocess.run(["git", "-C", str(REPO_DIR), "rev-parse", "HEAD"], capture_output=True, text=True,
                           timeout=10)
        if r.returncode == 0 and r.stdout.strip():
            rev = r.stdout.strip()
            d = subprocess.run(["git", "-C", str(REPO_DIR), "status", "--porcelain", "--", "models"],
                               capture_output=True, text=True, timeout=10)
            return rev + ("-dirty" if d.stdout.strip() else "")
    except Exception:
        pass
    return "unknown"


def cpu_has_fast_bf16() -> bool:
    """Whether this CPU computes bf16 matrix products natively (AMX or AVX512-BF16). Without either,
    torch's CPU autocast to bf16 emulates them: measured 10x slower than fp32 for a CNN training
    step on a 2-vCPU AVX2 EPYC (49 vs 5 s a batch of 512, one thread)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                return bool(flags & {"amx_bf16", "avx512_bf16"})
    except OSError:
        pass
    return False


def machine_description() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except Exception:
        pass
    import os
    s = f"{cpu}, {os.cpu_count()} cores, torch {torch.__version__}"
    if torch.cuda.is_available():
        s += f", cuda {torch.cuda.get_device_name(0)}"
    return s


def sha256_file(p) -> str:
    h = hashlib.sha256()
    with open(p, "rb") as f:
        for b in iter(lambda: f.read(1 << 20), b""):
            h.update(b)
    return h.hexdigest()


def f32list(a) -> list:
    """float32 array -> nested list of Python floats (exact float32 values, shortest repr)."""
    return np.asarray(a, dtype=np.float32).astype(np.float64).tolist()


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)
