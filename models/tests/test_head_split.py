import torch

from e2enav_train.nets import CNN, CNNLSTM, DeployHead, SteeringHead


def test_deploy_head_equals_bidirectional_last_step():
    for hidden in (64, 256):
        torch.manual_seed(hidden)
        head = SteeringHead(hidden).eval()
        with torch.no_grad():  # non-trivial biases
            for p in head.lstm.parameters():
                p.add_(0.05 * torch.randn_like(p))
        dep = DeployHead(head).eval()
        x = torch.randn(5, 8, 512)
        with torch.no_grad():
            assert (dep(x) - head(x)[:, -1]).abs().max().item() < 1e-5


def test_shapes():
    m = CNN().eval()
    assert m(torch.zeros(2, 360), torch.zeros(2, 3)).shape == (2, 2)
    assert m.trunk(torch.zeros(1, 360)).shape == (1, 22 * 256)
    c = CNNLSTM().eval()
    assert c.extractor(torch.zeros(3, 360), torch.zeros(3, 3)).shape == (3, 512)
    assert c(torch.zeros(2, 8, 360), torch.zeros(2, 8, 3)).shape == (2, 8, 2)
