import pytest
import torch

from ggconv.errors import GGConvError
from ggconv.training import CHECKPOINT_NAME, train


def _problem():
    torch.manual_seed(0)
    model = torch.nn.Linear(3, 1)
    x, y = torch.randn(64, 3), torch.randn(64, 1)
    return model, lambda: (((model(x) - y) ** 2).mean(), {})


def test_ctrl_c_stops_cleanly_and_resume_continues(tmp_path):
    model, loss = _problem()
    calls = {"n": 0}

    def interrupted_loss():
        calls["n"] += 1
        if calls["n"] == 8:
            raise KeyboardInterrupt
        return loss()

    result = train(model, interrupted_loss, epochs=20, lr=1e-2, out_dir=tmp_path, progress=False,
                   monitor_every=1, config={"a": 1})
    assert result.interrupted and result.epochs == 7
    assert (tmp_path / CHECKPOINT_NAME).exists()
    resumed_model, resumed_loss = _problem()
    result = train(resumed_model, resumed_loss, epochs=20, lr=1e-2, out_dir=tmp_path, resume=True,
                   progress=False, monitor_every=1, config={"a": 1})
    assert not result.interrupted and result.epochs == 20
    assert [h["epoch"] for h in result.history] == list(range(1, 21))
    # The same 20 epochs without an interruption give the same parameters.
    straight, straight_loss = _problem()
    train(straight, straight_loss, epochs=20, lr=1e-2, progress=False)
    for a, b in zip(resumed_model.parameters(), straight.parameters()):
        torch.testing.assert_close(a, b)


def test_resume_refuses_other_options_or_a_missing_checkpoint(tmp_path):
    model, loss = _problem()
    train(model, loss, epochs=3, lr=1e-2, out_dir=tmp_path, progress=False, config={"a": 1})
    with pytest.raises(GGConvError, match="options differ"):
        train(model, loss, epochs=5, lr=1e-2, out_dir=tmp_path, resume=True, progress=False, config={"a": 2})
    with pytest.raises(GGConvError, match="nothing to resume"):
        train(model, loss, epochs=5, lr=1e-2, out_dir=tmp_path / "empty", resume=True, progress=False)


def test_a_diverging_loss_is_an_error():
    model = torch.nn.Linear(1, 1)
    with pytest.raises(GGConvError, match="loss became"):
        train(model, lambda: (model.weight.sum() * float("inf"), {}), epochs=3, lr=1e-2, progress=False)
