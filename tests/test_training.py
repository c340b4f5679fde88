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

    result = train(
        model,
        interrupted_loss,
        epochs=20,
        lr=1e-2,
        out_dir=tmp_path,
        progress=False,
        monitor_every=1,
        config={"a": 1},
    )
    assert result.interrupted and result.epochs == 7
    assert (tmp_path / CHECKPOINT_NAME).exists()
    resumed_model, resumed_loss = _problem()
    result = train(
        resumed_model,
        resumed_loss,
        epochs=20,
        lr=1e-2,
        out_dir=tmp_path,
        resume=True,
        progress=False,
        monitor_every=1,
        config={"a": 1},
    )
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


def test_non_finite_parameters_are_an_error_not_a_linalg_traceback():
    model = torch.nn.Linear(2, 2)

    def loss():  # the SVD raises once a step has left the weights non-finite
        return torch.linalg.svdvals(model.weight).sum() * 0 + (model.weight**2).sum(), {}

    with torch.no_grad():
        model.weight.fill_(float("nan"))
    with pytest.raises(GGConvError, match="parameters became non-finite at epoch 1"):
        train(model, loss, epochs=3, lr=1e-2, progress=False)


def test_a_stop_rule_ends_the_run_with_the_parameters_that_met_it():
    straight, straight_loss = _problem()
    history = train(straight, straight_loss, epochs=200, lr=5e-2, progress=False, monitor_every=1).history
    values = [h["loss"] for h in history]  # values[k]: the loss after k steps
    threshold = 1.05 * min(values)
    first = next(k for k, v in enumerate(values) if v <= threshold)
    model, loss = _problem()
    result = train(
        model, loss, epochs=200, lr=5e-2, progress=False, stop=lambda value, terms: value <= threshold
    )
    assert result.converged and 0 < result.epochs == first < 199
    assert float(loss()[0].detach()) == pytest.approx(values[first], rel=1e-6)


def _least_squares():
    torch.manual_seed(0)
    model = torch.nn.Linear(3, 1).double()
    x, y = torch.randn(64, 3, dtype=torch.float64), torch.randn(64, 1, dtype=torch.float64)
    return model, x, y, lambda: (((model(x) - y) ** 2).mean(), {})


def test_lbfgs_reaches_the_least_squares_solution_and_stops_when_converged():
    model, x, y, loss = _least_squares()
    result = train(model, loss, epochs=200, lr=1.0, optimizer="lbfgs", progress=False, monitor_every=5)
    design = torch.cat([x, torch.ones(64, 1, dtype=torch.float64)], 1)
    solution = torch.linalg.lstsq(design, y).solution.ravel()
    fitted = torch.cat([model.weight.ravel(), model.bias]).detach()
    torch.testing.assert_close(fitted, solution, atol=1e-8, rtol=0)
    assert result.converged and result.epochs < 200


def test_adam_then_lbfgs_runs_both_phases_and_resumes_into_the_second(tmp_path):
    model, _, _, loss = _least_squares()
    first = train(
        model,
        loss,
        epochs=10,
        lr=1e-2,
        optimizer="adam+lbfgs",
        lbfgs_iters=0,
        out_dir=tmp_path,
        progress=False,
        config={"a": 1},
    )
    assert first.epochs == 10 and not first.converged
    model2, _, _, loss2 = _least_squares()
    resumed = train(
        model2,
        loss2,
        epochs=10,
        lr=1e-2,
        optimizer="adam+lbfgs",
        lbfgs_iters=100,
        out_dir=tmp_path,
        resume=True,
        progress=False,
        config={"a": 1},
    )
    assert 10 < resumed.epochs <= 110 and resumed.converged
    assert resumed.history[-1]["loss"] < first.history[-1]["loss"]


def test_an_unknown_optimizer_is_an_error():
    model, _, _, loss = _least_squares()
    with pytest.raises(GGConvError, match="--optimizer"):
        train(model, loss, epochs=3, lr=1e-2, optimizer="sgd", progress=False)


class _Offset(torch.nn.Module):
    """``1e8 + 10⁻³ |p - 100|²`` from p = 0: float32's spacing near 1e8 is 8, so its L-BFGS soon
    sees no change of the loss and stops; float64 finds the minimum p = 100."""

    def __init__(self):
        super().__init__()
        self.p = torch.nn.Parameter(torch.zeros(2))

    def forward(self):
        return 1e8 + 1e-3 * ((self.p - 100) ** 2).sum()


def test_a_stalled_lbfgs_ends_unless_on_stall_changes_the_run():
    model = _Offset()
    result = train(model, lambda: (model(), {}), epochs=50, lr=1.0, optimizer="lbfgs", progress=False)
    assert result.converged and result.epochs < 50 and (model.p < 50).all()  # stopped short, in float32

    model, calls = _Offset(), []

    def to_float64(epoch):
        calls.append(epoch)
        if model.p.dtype == torch.float64:
            return False
        model.double()
        return True

    train(
        model,
        lambda: (model(), {}),
        epochs=50,
        lr=1.0,
        optimizer="lbfgs",
        progress=False,
        on_stall=to_float64,
    )
    assert calls and model.p.dtype == torch.float64
    torch.testing.assert_close(model.p.detach(), torch.full((2,), 100.0, dtype=torch.float64))


class _Counter:
    """A state of the caller's own, kept in the checkpoint through ``extra_state``."""

    def __init__(self):
        self.n = 0

    def state_dict(self):
        return {"n": self.n}

    def load_state_dict(self, state):
        self.n = int(state["n"])


def _epochs_of_four(out_dir, resume=False, stop_at=None):
    """12 steps as 3 epochs of 4: after_step records each epoch and counts the steps."""
    model, loss = _problem()
    counter, calls = _Counter(), {"n": 0}

    def loss_fn():
        calls["n"] += 1
        if calls["n"] == stop_at:
            raise KeyboardInterrupt
        return loss()

    def after_step(steps, value, terms, seconds):
        counter.n += 1
        return {"epoch": steps // 4, "loss": value} if steps % 4 == 0 else None

    result = train(
        model,
        loss_fn,
        epochs=12,
        lr=1e-2,
        out_dir=out_dir,
        resume=resume,
        checkpoint_every=4,
        progress=False,
        fused=False,
        after_step=after_step,
        extra_state={"counter": counter},
        checkpoint_name="steps.safetensors",
        checkpoint_kind="steps-checkpoint",
    )
    return model, counter, result


def test_after_step_records_and_extra_state_resume_with_the_step(tmp_path):
    straight, counter, result = _epochs_of_four(tmp_path / "straight")
    assert [h["epoch"] for h in result.history] == [1, 2, 3] and counter.n == 12
    first = _epochs_of_four(tmp_path / "run", stop_at=6)[2]
    assert first.interrupted and first.epochs == 5 and (tmp_path / "run" / "steps.safetensors").exists()
    resumed, counter, again = _epochs_of_four(tmp_path / "run", resume=True)
    assert counter.n == 12 and again.history == result.history
    for a, b in zip(resumed.parameters(), straight.parameters()):
        assert torch.equal(a, b)
    model, loss = _problem()
    with pytest.raises(ValueError, match="after_step"):
        train(model, loss, epochs=3, lr=1.0, optimizer="lbfgs", progress=False, after_step=lambda *a: None)
