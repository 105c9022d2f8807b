"""Left-right mirror augmentation (`train.py --mirror P`).

The burger, its lidar and the physics are symmetric about the robot's x axis, so a demonstration
reflected in that axis is a demonstration too: beam i (angle i * 1 deg, counter-clockwise from the
robot's heading) swaps with beam (360 - i) mod 360, the goal's y and theta change sign, and so does
the commanded omega; x and v stay. The expert need not be symmetric itself (DWA's ties, A*'s grid):
a mirrored frame is what the mirrored expert would have done in the mirrored world.

The training tensors are already z-scored, so the sign change is done in normalised units:
a raw value u with mean m and std s is u_n = (u - m) / s, and -u normalises to -u_n - 2 m / s.
The lidar is normalised with one scalar mean/std for all beams, so it only needs the permutation.
"""
from __future__ import annotations

import numpy as np
import torch

from .preprocess import BEAMS

#: mirrored_scan[i] = scan[MIRROR_BEAMS[i]]: beam 0 (ahead) and beam 180 (behind) stay in place.
MIRROR_BEAMS = (-np.arange(BEAMS)) % BEAMS
#: goal components whose sign flips (y, theta); command components (omega)
GOAL_FLIP = (1, 2)
CMD_FLIP = (1,)


def _offsets(mean, std, idx, n) -> np.ndarray:
    """Per-component (scale, offset) of the mirror in normalised units: u_n -> scale * u_n + offset."""
    mean = np.asarray(mean, np.float64)
    std = np.asarray(std, np.float64)
    scale = np.ones(n, np.float64)
    offset = np.zeros(n, np.float64)
    for k in idx:
        scale[k] = -1.0
        offset[k] = -2.0 * mean[k] / std[k]
    return np.stack([scale, offset]).astype(np.float32)


class Mirror:
    """The mirror for one model's normalisation statistics (the metadata's "normalization" dict)."""

    def __init__(self, stats: dict, device: torch.device | str = "cpu"):
        self.beams = torch.from_numpy(MIRROR_BEAMS.astype(np.int64)).to(device)
        self.goal = torch.from_numpy(_offsets(stats["goal_mean"], stats["goal_std"], GOAL_FLIP, 3)).to(device)
        self.cmd = torch.from_numpy(_offsets(stats["cmd_mean"], stats["cmd_std"], CMD_FLIP, 2)).to(device)

    def lidar(self, lid: torch.Tensor) -> torch.Tensor:
        """Normalised scans [..., 360] -> their mirror images."""
        return lid.index_select(-1, self.beams)

    def goals(self, goal_n: torch.Tensor) -> torch.Tensor:
        return goal_n * self.goal[0] + self.goal[1]

    def cmds(self, cmd_n: torch.Tensor) -> torch.Tensor:
        return cmd_n * self.cmd[0] + self.cmd[1]

    def apply(self, flip: torch.Tensor, lid: torch.Tensor, goal_n: torch.Tensor, cmd_n: torch.Tensor):
        """Mirror the rows where `flip` (bool [N]) is set; the others pass unchanged."""
        f = flip[:, None]
        return (torch.where(f, self.lidar(lid), lid), torch.where(f, self.goals(goal_n), goal_n),
                torch.where(f, self.cmds(cmd_n), cmd_n))
