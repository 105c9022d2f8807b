"""The fine-tune's learning-rate schedule acts before early stopping ends the run: train.py's
predicate against torch's own ReduceLROnPlateau, and the patience dagger.py passes."""
import pytest
import torch

from e2enav_train import dagger, train


def epochs_trained_at_lowered_rate(patience: int, lr_patience: int, val_losses) -> int:
    """Drive a real ReduceLROnPlateau with train.py's early-stopping rule over scripted eval1 losses;
    count the epochs that ran after the rate had dropped."""
    opt = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=1e-3)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, mode="min", factor=0.5, patience=lr_patience)
    best, bad, lowered = float("inf"), 0, 0
    for val in val_losses:
        if opt.param_groups[0]["lr"] < 1e-3:
            lowered += 1
        sched.step(val)
        if val < best:
            best, bad = val, 0
        else:
            bad += 1
        if bad >= patience:
            break
    return lowered


# One improving epoch, then none: the worst case for a schedule that should act before the stop.
PLATEAU = [1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8, 1.9]


@pytest.mark.parametrize("patience,lr_patience", [(2, 0), (2, 1), (2, 2), (3, 0), (3, 1), (3, 2), (8, 2), (8, 6), (8, 7)])
def test_predicate_matches_torch(patience, lr_patience):
    lowered = epochs_trained_at_lowered_rate(patience, lr_patience, PLATEAU)
    assert (lowered > 0) == train.lr_drop_trained(patience, lr_patience), (patience, lr_patience, lowered)


def test_dagger_fine_tunes_at_the_lowered_rate_before_stopping():
    for patience in (2, 3, 4, 6):
        lr_patience = dagger.dagger_lr_patience(patience)
        assert train.lr_drop_trained(patience, lr_patience)
        assert epochs_trained_at_lowered_rate(patience, lr_patience, PLATEAU) >= 1
    # The pair dagger.py passed before stop 42 (--patience 2, --lr-patience 1) never trained at the lower rate.
    assert epochs_trained_at_lowered_rate(2, 1, PLATEAU) == 0


def test_train_warns_when_the_schedule_cannot_act(capsys, tmp_path):
    train.parse_args(["--model", "cnn", "--data", str(tmp_path), "--out", str(tmp_path / "o"), "--patience", "2", "--lr-patience", "1"])
    assert "the schedule never acts" in capsys.readouterr().out
    train.parse_args(["--model", "cnn", "--data", str(tmp_path), "--out", str(tmp_path / "o"), "--patience", "2", "--lr-patience", "0"])
    assert "never acts" not in capsys.readouterr().out
    with pytest.raises(SystemExit):
        train.parse_args(["--model", "cnn", "--data", str(tmp_path), "--out", str(tmp_path / "o"), "--patience", "0"])
