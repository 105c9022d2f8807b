"""The v expectile loss (expectile.py, train.py --v-expectile): its weights, the level it converges
to, and the trainer's use of it."""
import json
import math

import numpy as np
import pytest
import torch

from e2enav_train import expectile, train


def test_half_is_squared_error_exactly():
    pred, tgt = torch.randn(40, 2), torch.randn(40, 2)
    se = (pred - tgt) ** 2
    out = expectile.apply(se, pred, tgt, 0.5, torch.ones(40, dtype=torch.bool))
    assert torch.equal(out, se)


def test_factors_lean_on_over_speed_inside_the_mask_only():
    pred = torch.tensor([0.3, 0.1, 0.3, 0.1])
    tgt = torch.tensor([0.2, 0.2, 0.2, 0.2])
    mask = torch.tensor([True, True, False, False])
    f = expectile.v_factors(pred, tgt, 0.2, mask)
    assert f.tolist() == pytest.approx([1.6, 0.4, 1.0, 1.0])
    # ω's column is never touched
    se = torch.ones(4, 2)
    out = expectile.apply(se, torch.stack([pred, pred], 1), torch.stack([tgt, tgt], 1), 0.2, mask)
    assert out[:, 1].tolist() == [1.0] * 4 and out[:, 0].tolist() == pytest.approx([1.6, 0.4, 1.0, 1.0])


@pytest.mark.parametrize("tau", [0.5, 0.2, 0.1])
def test_a_constant_fit_lands_on_the_expectile_of_a_split_expert(tau):
    # the expert stops (v = 0) in 30 % of the same-looking states and drives on at 0.22 m/s in 70 %:
    # squared error buys the mean 0.154; the τ-expectile solves τ·0.7·(0.22 − e) = (1 − τ)·0.3·e
    y = torch.tensor([0.0] * 30 + [0.22] * 70)
    want = 0.22 * 0.7 * tau / (0.7 * tau + 0.3 * (1 - tau))
    e = torch.zeros(1, requires_grad=True)
    opt = torch.optim.SGD([e], lr=0.5)
    for _ in range(400):
        pred = e.expand(100)
        se = ((pred - y) ** 2)[:, None].repeat(1, 2)
        p2, t2 = torch.stack([pred, pred], 1), torch.stack([y, y], 1)
        loss = expectile.apply(se, p2, t2, tau, torch.ones(100, dtype=torch.bool))[:, 0].mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert e.item() == pytest.approx(want, abs=1e-4)
    if tau < 0.5:
        assert e.item() < 0.154 - 0.03  # well below the mean: the command leans toward the stops


def test_numpy_objective_matches_the_torch_loss():
    rng = np.random.default_rng(0)
    pred, tgt = rng.normal(size=(50, 2)).astype(np.float32), rng.normal(size=(50, 2)).astype(np.float32)
    mask = rng.random(50) < 0.5
    tp, tt = torch.from_numpy(pred), torch.from_numpy(tgt)
    want = expectile.apply((tp - tt) ** 2, tp, tt, 0.25, torch.from_numpy(mask)).mean().item()
    assert expectile.objective(pred, tgt, 0.25, mask) == pytest.approx(want, rel=1e-6)


def test_in_range_and_checks():
    c = np.array([0.1, 0.3, np.inf])
    assert expectile.in_range(c, 0.2).tolist() == [True, False, False]
    assert expectile.in_range(c, math.inf).tolist() == [True, True, True]
    for bad in (0.0, 1.0, -0.1, math.nan, math.inf):
        with pytest.raises(ValueError, match="--v-expectile"):
            expectile.check_tau(bad)
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="--v-expectile-range"):
            expectile.check_range(bad)


@pytest.mark.parametrize("model", ["cnn", "cnn_lstm"])
def test_train_with_the_expectile_records_it_and_picks_epochs_on_its_objective(train_pair, model):
    la, lb, s = train_pair(model, ["--v-expectile", "0.2"], epochs=2)
    assert "val_objective" not in la[0] and all("val_objective" in r for r in lb)
    assert lb[0]["train_loss"] != pytest.approx(la[0]["train_loss"], rel=1e-6)
    assert s["v_expectile"] == 0.2 and s["v_expectile_range"] is None and s["best_on"] == "val_objective"
    best = min(lb, key=lambda r: r["val_objective"])
    assert s["best_epoch"] == best["epoch"] and s["best_val_loss"] == pytest.approx(best["val_objective"])
    json.dumps(s, allow_nan=False)  # the summary is plain JSON (no Infinity for the every-frame range)


def test_train_refuses_bad_expectile_arguments(tmp_path, synth_root):
    base = ["--model", "cnn_lstm", "--data", str(synth_root), "--out", str(tmp_path / "x")]
    for extra in (["--v-expectile", "0"], ["--v-expectile", "1.5"], ["--v-expectile-range", "0"],
                  ["--v-expectile", "0.2", "--freeze-extractor"], ["--v-expectile", "0.2", "--head-modes", "3"]):
        with pytest.raises(SystemExit):
            train.parse_args(base + extra)
