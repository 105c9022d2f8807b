"""Network definitions (thesis ch. 2.5 CNN, ch. 3.3 CNN-LSTM) and the export-only deployment head.

Shapes: lidar [B,360] (normalised), goal [B,3] (normalised), cmd [B,2] (normalised v, omega).

Lidar trunk (both models): nine 'same' Conv1d layers, kernels 7,7,7,5,5,3,3,3,3, channels
32,32,32,64,64,128,128,256,256, MaxPool1d(2) after conv 3, 5, 7 and 9: 360->180->90->45->22 (floor),
flatten 22*256 = 5632.
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn

KERNELS = (7, 7, 7, 5, 5, 3, 3, 3, 3)
CHANNELS = (32, 32, 32, 64, 64, 128, 128, 256, 256)
POOL_AFTER = (2, 4, 6, 8)  # 0-based conv index followed by MaxPool1d(2)
LIDAR_FLAT = 22 * 256
SEQ_LEN = 8
FEATURE_SIZE = 512
VELOCITY_SIZE = 2  # (v, ω), CNN(velocity_input=True)


def _act(name: str) -> nn.Module:
    if name == "leaky_relu":
        return nn.LeakyReLU(0.01)
    if name == "tanh":
        return nn.Tanh()
    raise ValueError(name)


class LidarTrunk(nn.Module):
    def __init__(self, act: str, conv_dropout: float = 0.0):
        super().__init__()
        layers = []
        cin = 1
        for i, (k, c) in enumerate(zip(KERNELS, CHANNELS)):
            layers += [nn.Conv1d(cin, c, k, padding=k // 2), _act(act)]
            if i in POOL_AFTER:
                layers.append(nn.MaxPool1d(2))
                if conv_dropout > 0:
                    layers.append(nn.Dropout(conv_dropout))
            cin = c
        self.net = nn.Sequential(*layers)

    def forward(self, lidar: torch.Tensor) -> torch.Tensor:  # [B,360] -> [B,5632]
        return self.net(lidar.unsqueeze(1)).flatten(1)


class CNN(nn.Module):
    """Thesis ch. 2.5: lidar CNN + goal up-sampling dense layers (3->64->256->512), concat (6144),
    dense 6144->512->128->2. Leaky ReLU, dropout on conv blocks and dense layers.

    ``velocity_input`` (not in the thesis): the robot's measured (v, ω) [B,2], normalised with the
    command's statistics (the same quantity), joins the goal at the first dense layer (5->64). The
    expert (DWA) picks its command inside the window its current velocity allows, which a
    scan and a goal alone cannot show: at rest and at cruising speed the same frame asks for
    different commands (the start-up collisions of stop 30)."""

    kind = "cnn"

    def __init__(self, conv_dropout: float = 0.1, dense_dropout: float = 0.3, velocity_input: bool = False):
        super().__init__()
        self.velocity_input = velocity_input
        self.trunk = LidarTrunk("leaky_relu", conv_dropout)
        self.goal = nn.Sequential(nn.Linear(3 + (VELOCITY_SIZE if velocity_input else 0), 64), _act("leaky_relu"),
                                  nn.Linear(64, 256), _act("leaky_relu"), nn.Linear(256, 512), _act("leaky_relu"))
        self.head = nn.Sequential(nn.Dropout(dense_dropout), nn.Linear(LIDAR_FLAT + 512, 512), _act("leaky_relu"),
                                  nn.Dropout(dense_dropout), nn.Linear(512, 128), _act("leaky_relu"),
                                  nn.Linear(128, 2))

    def forward(self, lidar: torch.Tensor, goal: torch.Tensor, velocity: torch.Tensor | None = None) -> torch.Tensor:
        if self.velocity_input:
            if velocity is None:
                raise ValueError("CNN(velocity_input=True): forward needs the measured velocity [B,2]")
            goal = torch.cat([goal, velocity], dim=1)
        return self.head(torch.cat([self.trunk(lidar), self.goal(goal)], dim=1))


class FeatureExtractor(nn.Module):
    """Thesis ch. 3.3.1: same convolutions with tanh, no conv dropout; lidar 5632->256 and goal
    3->64->256 dense (tanh); concat -> 512 per-frame features."""

    def __init__(self, dropout: float = 0.2):
        super().__init__()
        self.trunk = LidarTrunk("tanh", 0.0)
        self.lidar_fc = nn.Sequential(nn.Dropout(dropout), nn.Linear(LIDAR_FLAT, 256), nn.Tanh())
        self.goal = nn.Sequential(nn.Linear(3, 64), nn.Tanh(), nn.Linear(64, 256), nn.Tanh())

    def forward(self, lidar: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return torch.cat([self.lidar_fc(self.trunk(lidar)), self.goal(goal)], dim=1)


# Smallest log-σ of a mixture component, in normalised units (σ ≥ 0.02 of a standard deviation):
# the expert's labels are near-deterministic, and an unbounded σ → 0 makes the likelihood blow up.
LOG_SIGMA_MIN = math.log(0.02)
LOG_SIGMA_MAX = math.log(4.0)
MODE_SPREAD = 1.0  # initial spread of a mixture's omega means (normalised units): see MixtureOut


class MixtureOut(nn.Module):
    """An output that can hold several modes: K diagonal Gaussians over the normalised (v, omega),
    with mixing weights, from the same dense layers as the plain output. A mean-squared-error fit
    answers "stop and turn hard left" / "stop and turn hard right" with their average — drive on,
    straight — while a mixture keeps both; the command is the most probable component's mean, so
    the policy commits to one. Trained by negative log-likelihood (``nll``).

    The dense output holds [K logits | K means of v | K means of omega | K log-σ v | K log-σ omega]
    (slices only, no reshape: the exported graph stays a plain chain of elementwise ops)."""

    def __init__(self, modes: int, hidden_in: int, dropout: float):
        super().__init__()
        if modes < 2:
            raise ValueError(f"MixtureOut: modes = {modes}, expected at least 2")
        self.modes = modes
        self.mlp = nn.Sequential(nn.Dropout(dropout), nn.Linear(hidden_in, 128), _act("leaky_relu"),
                                 nn.Linear(128, 5 * modes))
        self._spread_omega_means()

    @torch.no_grad()
    def _spread_omega_means(self, spread: float = MODE_SPREAD):
        """Offset the components' omega means symmetrically (−spread/2 … +spread/2, normalised
        units): components that start at one mean sit on a saddle of the likelihood and part only
        slowly; apart they take the turns' sides at once. Symmetric, so their average is unmoved."""
        k = self.modes
        last = self.mlp[3]
        last.bias[2 * k:3 * k] += torch.linspace(-spread / 2, spread / 2, k)

    def params(self, z: torch.Tensor):
        """(logits [...,K], mean v [...,K], mean omega [...,K], log-σ v [...,K], log-σ omega [...,K])."""
        y, k = self.mlp(z), self.modes
        ls = y[..., 3 * k:].clamp(LOG_SIGMA_MIN, LOG_SIGMA_MAX)
        return y[..., :k], y[..., k:2 * k], y[..., 2 * k:3 * k], ls[..., :k], ls[..., k:]

    def forward(self, z: torch.Tensor) -> torch.Tensor:  # [...,in] -> [...,2]: the top component's mean
        logits, mv, mw, _, _ = self.params(z)
        top = (logits == logits.amax(dim=-1, keepdim=True)).to(mv.dtype)  # ONNX Equal + ReduceMax
        top = top / top.sum(dim=-1, keepdim=True)  # a tie (never seen in float) averages the tied means
        return torch.stack([(top * mv).sum(-1), (top * mw).sum(-1)], dim=-1)

    def nll(self, z: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Negative log-likelihood of target [...,2] under the mixture, per sample [...]."""
        logits, mv, mw, lsv, lsw = self.params(z)
        dv = (target[..., :1] - mv) * torch.exp(-lsv)
        dw = (target[..., 1:] - mw) * torch.exp(-lsw)
        comp = -0.5 * (dv * dv + dw * dw) - lsv - lsw - math.log(2 * math.pi)
        return -torch.logsumexp(torch.log_softmax(logits, dim=-1) + comp, dim=-1)

    @torch.no_grad()
    def init_from_plain(self, plain: nn.Sequential, seed: int = 0, jitter: float = 0.05):
        """Start from a trained plain output (Dropout, Linear(in,128), LeakyReLU, Linear(128,2)):
        the same hidden layer; every component's mean = the plain output, its omega offset by the
        symmetric spread and its weights tilted a little at random (``jitter``, so the components
        can part); equal mixing weights, so the deployed command is their tie, the mean of the
        means: the plain output exactly with ``jitter = 0``, near it with the tilt (the shipped
        CNN-LSTM: eval1 MSE 0.0488 at the start against its own 0.0490); σ = 0.5."""
        self.mlp[1].load_state_dict(plain[1].state_dict())
        last, src, k = self.mlp[3], plain[3], self.modes
        g = torch.Generator().manual_seed(seed)
        last.weight.zero_()
        last.bias.zero_()
        for j, row in ((1, 0), (2, 1)):  # means of v, of omega
            scale = jitter * src.weight[row].abs().mean()
            for c in range(k):
                last.weight[j * k + c] = src.weight[row] + scale * torch.randn(src.weight.shape[1], generator=g)
                last.bias[j * k + c] = src.bias[row]
        last.bias[3 * k:] = math.log(0.5)
        self._spread_omega_means()


class SteeringHead(nn.Module):
    """Thesis ch. 3.3.2: one bidirectional LSTM layer over the 8-frame feature sequence, dense layers
    to (v, omega) at every time step. Output [B,T,2]; deployment uses step T-1. ``modes`` > 1: the
    dense layers end in a :class:`MixtureOut` (the output is its top component's mean)."""

    def __init__(self, hidden: int = 256, dropout: float = 0.3, modes: int = 1):
        super().__init__()
        self.hidden = hidden
        self.modes = modes
        self.lstm = nn.LSTM(FEATURE_SIZE, hidden, num_layers=1, batch_first=True, bidirectional=True)
        if modes > 1:
            self.out = MixtureOut(modes, 2 * hidden, dropout)
        else:
            self.out = nn.Sequential(nn.Dropout(dropout), nn.Linear(2 * hidden, 128), _act("leaky_relu"),
                                     nn.Linear(128, 2))

    def hidden_all(self, feats: torch.Tensor) -> torch.Tensor:  # [B,T,512] -> [B,T,2H]
        y, _ = self.lstm(feats)
        return y

    def forward(self, feats: torch.Tensor) -> torch.Tensor:  # [B,T,512] -> [B,T,2]
        return self.out(self.hidden_all(feats))

    def forward_last(self, feats: torch.Tensor) -> torch.Tensor:  # [B,T,512] -> [B,2]
        """``forward(feats)[:, -1]``, computed as the deployed head does (``hidden_last``)."""
        return self.out(self.hidden_last(feats))

    def loss_elements(self, feats: torch.Tensor, target: torch.Tensor, last: bool) -> torch.Tensor:
        """The training loss per element: squared error [...,2] (plain output) or the mixture's
        negative log-likelihood [...,1]; of the last step ([B,..]) or of every step ([B,T,..])."""
        z = self.hidden_last(feats) if last else self.hidden_all(feats)
        if self.modes > 1:
            return self.out.nll(z.float(), target).unsqueeze(-1)
        return (self.out(z).float() - target) ** 2

    def hidden_last(self, feats: torch.Tensor) -> torch.Tensor:  # [B,T,512] -> [B,2H]
        """``hidden_all(feats)[:, -1]`` with this head's own parameters (so it trains them), computed as
        the deployed head does (``DeployHead``): the forward direction over all T steps, the
        backward direction's single step on the last frame from a zero state. About half the work
        of the full bidirectional pass, for a loss on the last step only."""
        lstm, h = self.lstm, self.hidden
        xp = feats @ lstm.weight_ih_l0.T + (lstm.bias_ih_l0 + lstm.bias_hh_l0)  # [B,T,4h], all steps at once
        hf = feats.new_zeros(feats.shape[0], h)
        cf = hf
        for t in range(feats.shape[1]):
            g = xp[:, t] + hf @ lstm.weight_hh_l0.T
            i, f, gg, o = g.split(h, dim=1)
            cf = torch.sigmoid(f) * cf + torch.sigmoid(i) * torch.tanh(gg)
            hf = torch.sigmoid(o) * torch.tanh(cf)
        g = feats[:, -1] @ lstm.weight_ih_l0_reverse.T + (lstm.bias_ih_l0_reverse + lstm.bias_hh_l0_reverse)
        i, _, gg, o = g.split(h, dim=1)
        hb = torch.sigmoid(o) * torch.tanh(torch.sigmoid(i) * torch.tanh(gg))
        return torch.cat([hf, hb], dim=1)


class CNNLSTM(nn.Module):
    kind = "cnn_lstm"

    def __init__(self, hidden: int = 256, extractor_dropout: float = 0.2, head_dropout: float = 0.3,
                 head_modes: int = 1):
        super().__init__()
        self.extractor = FeatureExtractor(extractor_dropout)
        self.head = SteeringHead(hidden, head_dropout, head_modes)

    def forward(self, lidar_seq: torch.Tensor, goal_seq: torch.Tensor) -> torch.Tensor:
        """Convenience full forward: lidar_seq [B,T,360], goal_seq [B,T,3] -> [B,T,2]."""
        b, t = lidar_seq.shape[:2]
        f = self.extractor(lidar_seq.reshape(b * t, -1), goal_seq.reshape(b * t, -1)).reshape(b, t, -1)
        return self.head(f)


class DeployHead(nn.Module):
    """Export-only equivalent of ``SteeringHead(x)[:, -1]``.

    At the last time step the backward direction has only seen the last frame (from a zero state),
    so the output equals: forward LSTM over all T steps -> h_fw[T-1]; ONE backward LSTM cell step on
    x[T-1] from h=c=0 (the recurrent matmul vanishes) -> h_bw; dense layers on [h_fw, h_bw].
    Input features [B,T,512] (oldest first) -> cmd [B,2]."""

    def __init__(self, head: SteeringHead):
        super().__init__()
        h = head.hidden
        self.hidden = h
        src = head.lstm
        self.fw = nn.LSTM(FEATURE_SIZE, h, num_layers=1, batch_first=True, bidirectional=False)
        with torch.no_grad():
            self.fw.weight_ih_l0.copy_(src.weight_ih_l0)
            self.fw.weight_hh_l0.copy_(src.weight_hh_l0)
            self.fw.bias_ih_l0.copy_(src.bias_ih_l0)
            self.fw.bias_hh_l0.copy_(src.bias_hh_l0)
        self.bw_cell = nn.Linear(FEATURE_SIZE, 4 * h)  # gates i,f,g,o (PyTorch order)
        with torch.no_grad():
            self.bw_cell.weight.copy_(src.weight_ih_l0_reverse)
            self.bw_cell.bias.copy_(src.bias_ih_l0_reverse + src.bias_hh_l0_reverse)
        # only the Linear/activation part of the output MLP (dropout is identity in eval); a
        # mixture output as it is (its dropout, identity in eval, is not exported)
        if isinstance(head.out, MixtureOut):
            self.out = head.out
        else:
            self.out = nn.Sequential(*[m for m in head.out if not isinstance(m, nn.Dropout)])

    def forward(self, feats: torch.Tensor) -> torch.Tensor:
        y, _ = self.fw(feats)
        h_fw = y[:, -1]
        g = self.bw_cell(feats[:, -1])
        h = self.hidden
        i = torch.sigmoid(g[:, 0:h])
        gg = torch.tanh(g[:, 2 * h:3 * h])
        o = torch.sigmoid(g[:, 3 * h:4 * h])
        h_bw = o * torch.tanh(i * gg)  # c = f*0 + i*g
        return self.out(torch.cat([h_fw, h_bw], dim=1))


class HeadProjection(nn.Module):
    """The per-frame part of :class:`DeployHead`: both directions' input projections
    ``W_ih·x + b_ih + b_hh``. They depend on one frame only, so the runtime computes them once,
    when the frame arrives, and keeps them in its ring beside the features.
    features [B,512] -> gates [B,8H] = [forward gates 4H | backward gates 4H] (PyTorch order i,f,g,o)."""

    def __init__(self, deploy: DeployHead):
        super().__init__()
        h = deploy.hidden
        self.proj = nn.Linear(FEATURE_SIZE, 8 * h)
        with torch.no_grad():
            self.proj.weight.copy_(torch.cat([deploy.fw.weight_ih_l0, deploy.bw_cell.weight], dim=0))
            self.proj.bias.copy_(torch.cat([deploy.fw.bias_ih_l0 + deploy.fw.bias_hh_l0, deploy.bw_cell.bias]))

    def forward(self, feats: torch.Tensor) -> torch.Tensor:
        return self.proj(feats)


class HeadRecurrence(nn.Module):
    """The per-tick rest of :class:`DeployHead` on projected frames: the forward LSTM's recurrent
    part over the window (step 0 starts from h = c = 0, so its recurrent matmul vanishes), the one
    backward cell step from the newest frame's backward gates, and the output MLP.
    fw_gates [B,T,4H] (oldest first), bw_gates [B,4H] -> cmd [B,2]. Exported with T unrolled."""

    def __init__(self, deploy: DeployHead):
        super().__init__()
        self.hidden = deploy.hidden
        self.w_hh_t = nn.Parameter(deploy.fw.weight_hh_l0.detach().t().contiguous().clone())  # [H,4H]
        self.out = deploy.out

    def _cell(self, g: torch.Tensor, c):
        h = self.hidden
        i = torch.sigmoid(g[:, 0:h])
        gg = torch.tanh(g[:, 2 * h:3 * h])
        o = torch.sigmoid(g[:, 3 * h:4 * h])
        c = i * gg if c is None else torch.sigmoid(g[:, h:2 * h]) * c + i * gg
        return o * torch.tanh(c), c

    def forward(self, fw_gates: torch.Tensor, bw_gates: torch.Tensor) -> torch.Tensor:
        h_fw, c = self._cell(fw_gates[:, 0], None)
        for t in range(1, fw_gates.shape[1]):
            h_fw, c = self._cell(fw_gates[:, t] + h_fw @ self.w_hh_t, c)
        h_bw, _ = self._cell(bw_gates, None)
        return self.out(torch.cat([h_fw, h_bw], dim=1))


def random_cnn_inputs(model: nn.Module, n: int, g: torch.Generator) -> tuple[tuple, dict]:
    """Random normalised CNN inputs for an export check: (PyTorch args, onnxruntime feed), the
    measured velocity included for a model that takes it."""
    lid, gl = torch.randn(n, 360, generator=g), torch.randn(n, 3, generator=g)
    args = (lid, gl)
    if getattr(model, "velocity_input", False):
        args += (torch.randn(n, VELOCITY_SIZE, generator=g),)
    return args, dict(zip(("lidar", "goal", "velocity"), (a.numpy() for a in args)))


def build_model(config: dict) -> nn.Module:
    kind = config["kind"]
    if kind == "cnn":
        return CNN(config.get("conv_dropout", 0.1), config.get("dense_dropout", 0.3), config.get("velocity_input", False))
    if kind == "cnn_lstm":
        return CNNLSTM(config.get("hidden", 256), config.get("extractor_dropout", 0.2),
                       config.get("head_dropout", 0.3), config.get("head_modes", 1))
    raise ValueError(f"unknown model kind {kind!r}")


def default_config(kind: str) -> dict:
    if kind == "cnn":
        return {"kind": "cnn", "conv_dropout": 0.1, "dense_dropout": 0.3}
    if kind == "cnn_lstm":
        return {"kind": "cnn_lstm", "hidden": 256, "extractor_dropout": 0.2, "head_dropout": 0.3,
                "sequence_length": SEQ_LEN}
    raise ValueError(kind)
