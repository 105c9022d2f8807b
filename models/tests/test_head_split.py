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


def test_forward_last_equals_the_full_head_and_trains_its_parameters():
    torch.manual_seed(3)
    head = SteeringHead(64).eval()
    with torch.no_grad():
        for p in head.lstm.parameters():
            p.add_(0.05 * torch.randn_like(p))
    x = torch.randn(6, 8, 512)
    with torch.no_grad():
        assert (head.forward_last(x) - head(x)[:, -1]).abs().max().item() < 1e-5
    head.forward_last(x).square().sum().backward()
    lstm = head.lstm
    for p in (lstm.weight_ih_l0, lstm.weight_hh_l0, lstm.weight_ih_l0_reverse, head.out[1].weight):
        assert p.grad is not None and p.grad.abs().sum() > 0
    # the backward direction's recurrent weights never act on the last step
    assert lstm.weight_hh_l0_reverse.grad is None


def test_shapes():
    m = CNN().eval()
    assert m(torch.zeros(2, 360), torch.zeros(2, 3)).shape == (2, 2)
    assert m.trunk(torch.zeros(1, 360)).shape == (1, 22 * 256)
    c = CNNLSTM().eval()
    assert c.extractor(torch.zeros(3, 360), torch.zeros(3, 3)).shape == (3, 512)
    assert c(torch.zeros(2, 8, 360), torch.zeros(2, 8, 3)).shape == (2, 8, 2)
