"""The two-mode output (nets.MixtureOut): its likelihood, the command it deploys, its start from a
plain output, that it keeps two modes where a squared-error fit averages them, and the whole
train → export → import chain with it."""
import json

import numpy as np
import pytest
import torch
import torch.nn as nn

from e2enav_train import export, onnx_import, train
from e2enav_train.nets import MODE_SPREAD, MixtureOut, SteeringHead


def _reference_nll(out: MixtureOut, z, target):
    logits, mv, mw, lsv, lsw = out.params(z)
    comp = torch.distributions.Independent(
        torch.distributions.Normal(torch.stack([mv, mw], -1), torch.stack([lsv, lsw], -1).exp()), 1)
    mix = torch.distributions.MixtureSameFamily(torch.distributions.Categorical(logits=logits), comp)
    return -mix.log_prob(target)


def test_nll_is_the_mixture_likelihood_and_the_command_is_the_top_component():
    torch.manual_seed(0)
    out = MixtureOut(3, 16, 0.0).eval()
    z, target = torch.randn(64, 16), torch.randn(64, 2)
    with torch.no_grad():
        torch.testing.assert_close(out.nll(z, target), _reference_nll(out, z, target), atol=1e-5, rtol=1e-5)
        logits, mv, mw, _, _ = out.params(z)
        k = logits.argmax(-1)
        expect = torch.stack([mv.gather(1, k[:, None])[:, 0], mw.gather(1, k[:, None])[:, 0]], -1)
        torch.testing.assert_close(out(z), expect)
    with pytest.raises(ValueError, match="at least 2"):
        MixtureOut(1, 16, 0.0)


def test_init_from_plain_starts_at_the_plain_output():
    """Each component's mean is the plain output (omega offset by the symmetric spread), and the
    deployed command, with the mixing weights tied, is the plain output itself."""
    torch.manual_seed(1)
    plain = SteeringHead(hidden=8, modes=1).out.eval()
    z = torch.randn(32, 16)
    for k in (2, 3):
        mix = MixtureOut(k, 16, 0.0).eval()
        mix.init_from_plain(plain, jitter=0.0)
        with torch.no_grad():
            logits, mv, mw, lsv, _ = mix.params(z)
            ref = plain(z)
            torch.testing.assert_close(mix(z), ref, atol=1e-6, rtol=0)
        offsets = np.linspace(-MODE_SPREAD / 2, MODE_SPREAD / 2, k)
        for c in range(k):
            torch.testing.assert_close(mv[:, c], ref[:, 0], atol=1e-6, rtol=0)
            torch.testing.assert_close(mw[:, c], ref[:, 1] + float(offsets[c]), atol=1e-6, rtol=0)
        assert torch.equal(logits, torch.zeros_like(logits))
        torch.testing.assert_close(lsv, torch.full_like(lsv, float(np.log(0.5))))
    mix.init_from_plain(plain, seed=3)  # with the default jitter the weights are tilted apart
    with torch.no_grad():
        _, mv, _, _, _ = mix.params(z)
    assert (mv[:, 0] - mv[:, 1]).abs().max() > 1e-4


def test_a_mixture_keeps_two_modes_where_squared_error_averages_them():
    """Half the labels turn hard left (omega +1), half hard right (-1), from the same input: the
    squared-error fit commands about 0 (straight on), the mixture commits to one side."""
    torch.manual_seed(2)
    z = torch.randn(1, 16).repeat(256, 1)
    target = torch.zeros(256, 2)
    target[:, 1] = torch.where(torch.arange(256) % 2 == 0, 1.0, -1.0)
    plain = nn.Sequential(nn.Linear(16, 32), nn.LeakyReLU(0.01), nn.Linear(32, 2))
    mix = MixtureOut(2, 16, 0.0)
    opt_p, opt_m = torch.optim.Adam(plain.parameters(), 1e-2), torch.optim.Adam(mix.parameters(), 1e-2)
    for _ in range(400):
        opt_p.zero_grad()
        ((plain(z) - target) ** 2).mean().backward()
        opt_p.step()
        opt_m.zero_grad()
        mix.nll(z, target).mean().backward()
        opt_m.step()
    with torch.no_grad():
        w_plain, w_mix = float(plain(z[:1])[0, 1]), float(mix.eval()(z[:1])[0, 1])
        _, _, mw, _, _ = mix.params(z[:1])
    assert abs(w_plain) < 0.1
    assert abs(abs(w_mix) - 1.0) < 0.1
    assert sorted(np.round(mw[0].numpy()).tolist()) == [-1.0, 1.0]  # both modes are kept


@pytest.fixture(scope="module")
def exported(tmp_path_factory, synth_root):
    out = tmp_path_factory.mktemp("exp_mix")
    export.main(["--random-init", "--seed", "2", "--model", "cnn_lstm", "--data", str(synth_root), "--out", str(out)])
    return out


def test_train_export_import_a_mixture_head(tmp_path, synth_root, exported):
    common = ["--model", "cnn_lstm", "--data", str(synth_root), "--batch", "16", "--no-progress",
              "--loss-steps", "last", "--freeze-extractor"]
    base = common + ["--epochs", "2", "--init-from", str(exported / "cnn_lstm.json")]
    t = train.main(base + ["--head-modes", "3", "--out", str(tmp_path / "mix")])
    s = json.loads((tmp_path / "mix" / "summary.json").read_text())
    assert s["head_modes"] == 3 and s["best_on"] == "val_nll" and s["model_config"]["head_modes"] == 3
    log = json.loads((tmp_path / "mix" / "log.json").read_text())
    assert all(np.isfinite(r["val_nll"]) and np.isfinite(r["val_loss"]) for r in log)
    assert s["best_val_loss"] == min(r["val_nll"] for r in log)
    # the frozen extractor and the LSTM start as the export's; the mixture's hidden layer too
    m0, _, _ = onnx_import.import_model(exported / "cnn_lstm.json")
    assert all(torch.equal(v, t.model.extractor.state_dict()[k]) for k, v in m0.extractor.state_dict().items())
    # export: the graphs end in the top component's mean; the import reproduces ONNX and the model
    rep = export.main(["--ckpt", str(tmp_path / "mix"), "--out", str(tmp_path / "exp")])
    assert rep["head_split_err"] < 1e-5 and rep["head_ort_err"] < 1e-5
    assert onnx_import.check(tmp_path / "exp" / "cnn_lstm.json") < 1e-5
    m1, _, _ = onnx_import.import_model(tmp_path / "exp" / "cnn_lstm.json")
    assert isinstance(m1.head.out, MixtureOut) and m1.head.out.modes == 3
    feats = torch.randn(5, 8, 512)
    with torch.no_grad():
        torch.testing.assert_close(m1.head(feats)[:, -1], t.model.eval().head(feats)[:, -1], atol=1e-5, rtol=0)
    # fine-tuning the mixture export again keeps its modes; another count is refused
    again = common + ["--epochs", "1", "--init-from", str(tmp_path / "exp" / "cnn_lstm.json")]
    t2 = train.main(again + ["--head-modes", "3", "--out", str(tmp_path / "again")])
    assert json.loads((tmp_path / "again" / "summary.json").read_text())["init_val"]["val_nll"] == pytest.approx(
        min(r["val_nll"] for r in log), abs=1e-4)  # it starts where the export left off
    assert isinstance(t2.model.head.out, MixtureOut)
    with pytest.raises(SystemExit, match="modes"):
        train.main(again + ["--head-modes", "2", "--out", str(tmp_path / "x")])


def test_mixture_head_refusals(tmp_path, synth_root, exported):
    with pytest.raises(SystemExit):
        train.main(["--model", "cnn", "--data", str(synth_root), "--head-modes", "2", "--out", str(tmp_path / "c")])
    with pytest.raises(SystemExit, match="freeze-extractor"):
        train.main(["--model", "cnn_lstm", "--data", str(synth_root), "--epochs", "1", "--batch", "16", "--chunk", "8",
                    "--no-progress", "--init-from", str(exported / "cnn_lstm.json"), "--loss-steps", "last",
                    "--head-modes", "2", "--out", str(tmp_path / "nf")])


def test_linear_probe_separates_what_is_separable_and_not_noise():
    from e2enav_train.close_probe import linear_probe
    rng = np.random.default_rng(0)
    x = rng.normal(size=(800, 20)).astype(np.float32)
    groups = np.repeat(np.arange(80), 10)
    y = (x[:, 3] + 0.1 * rng.normal(size=800) > 0.5).astype(np.float32)
    r = linear_probe(x, y, groups)
    assert r["balanced_accuracy"] > 0.9 and r["held_out_frames"] == 200  # whole groups held out
    noise = rng.integers(0, 2, 800).astype(np.float32)
    assert abs(linear_probe(x, noise, groups)["balanced_accuracy"] - 0.5) < 0.1
