"""Training loop shared by the task commands: Adam, progress bar, checkpoints, resume, Ctrl-C.

A run keeps ``checkpoint.pt`` in its output folder every ``checkpoint_every`` epochs (and when it
is interrupted); ``resume=True`` continues from it to the requested number of epochs. Ctrl-C
stops cleanly after the current epoch: the caller still gets the model as trained so far and
writes its results (``TrainResult.interrupted`` says so).
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import torch

from ._files import atomic_write
from .errors import GGConvError

CHECKPOINT_NAME = "checkpoint.pt"


@dataclass
class TrainResult:
    epochs: int                       # epochs done in total (including resumed ones)
    seconds: float                    # wall time of the training itself (all sittings)
    interrupted: bool
    history: list[dict] = field(default_factory=list)  # {"epoch", "loss", terms..., monitors...}


def resolve_device(name: str | None) -> torch.device:
    """``cpu``, ``cuda`` or None (cuda where available)."""
    if name in (None, "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise GGConvError("--device cuda asked for, but torch sees no CUDA device here")
    if name not in ("cpu", "cuda"):
        raise GGConvError(f"unknown device {name!r}; choose cpu or cuda")
    return torch.device(name)


def train(model: torch.nn.Module, loss_fn: Callable[[], tuple[torch.Tensor, dict]], *, epochs: int,
          lr: float, out_dir: Path | None = None, resume: bool = False, checkpoint_every: int = 500,
          monitor: Callable[[], dict] | None = None, monitor_every: int = 50,
          description: str = "training", progress: bool = True,
          config: dict | None = None) -> TrainResult:
    """Minimize ``loss_fn()`` over ``model``'s parameters with Adam (default betas) for ``epochs``.

    ``loss_fn`` returns the loss and a dict of floats (its terms); ``monitor`` (optional) returns
    more floats (ER, EOR, ...) every ``monitor_every`` epochs, shown in the progress bar and kept
    in the history. ``config`` is stored in the checkpoint; resuming with a different config is
    refused, since the result would mix two setups.
    """
    if epochs < 0:
        raise GGConvError(f"the number of epochs must be >= 0, got {epochs}")
    if not lr > 0:
        raise GGConvError(f"the learning rate must be positive, got {lr}")
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    start, seconds, history = 0, 0.0, []
    checkpoint = out_dir / CHECKPOINT_NAME if out_dir is not None else None
    if resume:
        if checkpoint is None or not checkpoint.exists():
            raise GGConvError(f"nothing to resume: no {CHECKPOINT_NAME} in {out_dir}")
        state = torch.load(checkpoint, map_location="cpu", weights_only=False)
        if config is not None and state.get("config") != config:
            changed = sorted(k for k in set(config) | set(state.get("config", {}))
                             if config.get(k) != state.get("config", {}).get(k))
            raise GGConvError(f"cannot resume {out_dir}: options differ from the checkpoint's ({', '.join(changed)})")
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        start, seconds, history = state["epoch"], state["seconds"], state["history"]
        torch.set_rng_state(state["rng"])

    def save(epoch: int, elapsed: float) -> None:
        if checkpoint is None:
            return
        state = {"model": model.state_dict(), "optimizer": optimizer.state_dict(), "epoch": epoch,
                 "seconds": elapsed, "history": history, "rng": torch.get_rng_state(), "config": config}
        with atomic_write(checkpoint, "wb") as fh:
            torch.save(state, fh)

    bar = _progress(start, epochs, description, progress)
    epoch, interrupted, t0 = start, False, time.perf_counter()
    try:
        while epoch < epochs:
            optimizer.zero_grad(set_to_none=True)
            loss, terms = loss_fn()
            if not torch.isfinite(loss):
                raise GGConvError(f"the loss became {float(loss.detach())} at epoch {epoch + 1}; "
                                  "try a smaller learning rate")
            loss.backward()
            optimizer.step()
            epoch += 1
            if epoch % monitor_every == 0 or epoch == epochs or epoch == start + 1:
                record = {"epoch": epoch, "loss": float(loss.detach()), **terms}
                if monitor is not None:
                    with torch.no_grad():
                        record.update(monitor())
                history.append(record)
                bar.set_postfix({k: f"{v:.3g}" for k, v in record.items() if k != "epoch"}, refresh=False)
            bar.update(1)
            if checkpoint_every and epoch % checkpoint_every == 0 and epoch < epochs:
                save(epoch, seconds + time.perf_counter() - t0)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    seconds += time.perf_counter() - t0
    if interrupted or epochs > start:
        save(epoch, seconds)
    return TrainResult(epoch, seconds, interrupted, history)


def _progress(start: int, total: int, description: str, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=start, desc=description, unit="epoch", disable=not enabled,
                dynamic_ncols=True, mininterval=0.5, leave=False)
