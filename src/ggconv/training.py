"""Training loop shared by the task commands: Adam and/or L-BFGS, progress bar, checkpoints,
resume, Ctrl-C.

A run keeps ``checkpoint.safetensors`` (or the name its caller gives; :mod:`ggconv.serialization`:
data only, checksummed) in its output folder every ``checkpoint_every`` epochs (and when it
is interrupted); ``resume=True`` continues from it to the requested number of epochs. Ctrl-C
stops cleanly after the current epoch: the caller still gets the model as trained so far and
writes its results (``TrainResult.interrupted`` says so). A caller that trains on mini-batches
(``ggconv field``) counts steps as epochs and keeps its batch order, validation and records through
``after_step`` and ``extra_state``.
"""

from __future__ import annotations

import contextlib
import copy
import signal
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from tqdm.auto import tqdm

from ._files import array_fingerprint
from .errors import GGConvError

if TYPE_CHECKING:  # torch is imported where it is used: the CLI's parser reads OPTIMIZERS, and
    import torch  # `ggconv render` / `info` / `--help` should not wait two seconds for torch

CHECKPOINT_NAME = "checkpoint.safetensors"
#: checkpoints of ggconv before 0.2 (pickles, which are never loaded: they can run code)
LEGACY_CHECKPOINTS = ("checkpoint.pt", "field-checkpoint.pt")


def read_checkpoint(out_dir: Path, name: str = CHECKPOINT_NAME, kind: str = "checkpoint") -> dict:
    """The checkpoint ``name`` in the run folder ``out_dir``, as :func:`write_checkpoint` wrote it.

    Args:
        out_dir: the run folder given to ``--resume``.
        name: the checkpoint's file name (default :data:`CHECKPOINT_NAME`).
        kind: its :mod:`ggconv.serialization` kind (default ``"checkpoint"``).

    Returns:
        The saved state (a dict).

    Raises:
        GGConvError: there is no checkpoint, only an earlier version's pickle
            (:data:`LEGACY_CHECKPOINTS`), or it is damaged, of another kind, not a dict, or larger than
            the memory available to load it (:func:`ggconv.serialization.load_state`).
    """
    from .serialization import load_state  # lazy: imports torch

    path = Path(out_dir) / name
    if not path.exists():
        legacy = next((n for n in LEGACY_CHECKPOINTS if (Path(out_dir) / n).exists()), None)
        if legacy is not None:
            raise GGConvError(
                f"cannot resume {out_dir}: its {legacy} was written by ggconv before 0.2 as a pickle, "
                "which ggconv no longer loads (loading a pickle can run any code it holds); "
                "start the run again with --overwrite"
            )
        raise GGConvError(f"nothing to resume: no {name} in {out_dir}")
    state = load_state(path, kind, what="a ggconv checkpoint", remedy="start the run again with --overwrite")
    if not isinstance(state, dict):
        raise GGConvError(f"{path}: not a ggconv checkpoint")
    return state


def write_checkpoint(path: Path, state: dict, kind: str = "checkpoint") -> None:
    """Write ``state`` as the checkpoint ``path`` (atomically; see :func:`read_checkpoint`).

    Args:
        path: the checkpoint file.
        state: what :func:`ggconv.serialization.save_state` stores: dicts, lists, tuples, numbers,
            strings, tensors and numpy arrays.
        kind: its :mod:`ggconv.serialization` kind (default ``"checkpoint"``).

    Raises:
        TypeError: ``state`` holds a value of a type a state file cannot store.
    """
    from .serialization import save_state  # lazy: imports torch

    save_state(path, state, kind)


def check_resume_config(out_dir: Path, saved: dict | None, config: dict) -> None:
    """Refuse to resume ``out_dir`` when its checkpoint's configuration ``saved`` is not ``config``.

    The result would mix two setups.

    Args:
        out_dir: the run folder (named in the error).
        saved: the configuration stored in the checkpoint (None, or anything but a dict, counts as
            an empty one).
        config: this run's configuration (:func:`resume_config`).

    Raises:
        GGConvError: naming the options that differ (and saying so where the mesh is one of them).
    """
    saved = saved if isinstance(saved, dict) else {}
    if saved == config:
        return
    changed = sorted(k for k in set(config) | set(saved) if config.get(k) != saved.get(k))
    if "mesh" in changed:
        raise GGConvError(
            f"cannot resume {out_dir}: its checkpoint was trained on another mesh "
            f"(options differ from the checkpoint's: {', '.join(changed)})"
        )
    raise GGConvError(f"cannot resume {out_dir}: options differ from the checkpoint's ({', '.join(changed)})")


def restore(out_dir: Path, name: str, restore_fn: Callable[[], None]) -> None:
    """Run ``restore_fn``, turning a checkpoint that does not fit the run into an error that names the file.

    Args:
        out_dir: the run folder.
        name: the checkpoint's file name in ``out_dir``.
        restore_fn: loads a checkpoint's values into a model and its optimizer; called with no
            arguments.

    Raises:
        GGConvError: ``restore_fn`` failed on the checkpoint's contents (raised ``KeyError``,
            ``TypeError``, ``ValueError``, ``RuntimeError`` or ``IndexError``, whose first line, up to
            200 characters, the message quotes).
    """
    try:
        restore_fn()
    except (KeyError, TypeError, ValueError, RuntimeError, IndexError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else exc.__class__.__name__
        raise GGConvError(
            f"{Path(out_dir) / name}: does not fit this run ({reason[:200]}); "
            "start the run again with --overwrite"
        ) from None


def check_optimizer_state(saved: dict, params: list) -> None:
    """Raise ``ValueError`` unless the optimizer state ``saved`` belongs to ``params``.

    Each tensor of a parameter's state must be a scalar, of that parameter's shape (Adam's moments) or
    of all the parameters' size (L-BFGS's flat vectors). ``load_state_dict`` checks none of this, and
    a wrong shape would fail mid-training instead of at the start.

    Args:
        saved: an optimizer's ``state_dict()``; its ``"state"`` maps parameter indices to dicts of
            values (tensors, or lists of them).
        params: the parameters the optimizer is built on, in order.

    Raises:
        ValueError: the state names a parameter that is not an index into ``params`` (or its entry
            is not a dict), or holds a tensor of another shape.
    """
    import torch  # lazy: keeps torch out of `ggconv --help`

    total = sum(p.numel() for p in params)
    for index, entry in saved.get("state", {}).items():
        if not isinstance(index, int) or not 0 <= index < len(params) or not isinstance(entry, dict):
            raise ValueError(f"the optimizer state names parameter {index!r} of {len(params)}")
        values = [v for value in entry.values() for v in (value if isinstance(value, list) else [value])]
        for value in values:
            if (
                isinstance(value, torch.Tensor)
                and value.dim()
                and value.shape != params[index].shape
                and value.numel() != total
            ):
                raise ValueError(
                    f"the optimizer state holds a {tuple(value.shape)} tensor for a "
                    f"{tuple(params[index].shape)} parameter"
                )


def resume_config(options: dict, vertices, mesh_ops) -> dict:
    """What a resumed run must share with its checkpoint: the options and the mesh.

    The options except the epoch budgets (a resumed run may be given more) and the checkpoint
    interval, and the mesh — its normalized coordinates and Laplacian — so that ``--resume`` into
    another mesh's run is refused (:func:`check_resume_config`).

    Args:
        options: the run's options.
        vertices (np.ndarray): the mesh's normalized coordinates (docs/paper.md#frame).
        mesh_ops (ggconv.operators.Operators): the mesh's operators (its ``laplacian`` is hashed).

    Returns:
        ``options`` without ``epochs``, ``lbfgs_iters`` and ``checkpoint_every``, with ``"mesh"``: a
            fingerprint of the coordinates and of ``L``.
    """
    lap = mesh_ops.laplacian
    return {
        **{k: v for k, v in options.items() if k not in ("epochs", "lbfgs_iters", "checkpoint_every")},
        "mesh": array_fingerprint("ggconv-training-mesh", vertices, lap.indptr, lap.indices, lap.data),
    }


@dataclass
class TrainResult:
    """What :func:`train` returns.

    Attributes:
        epochs: epochs done in total (including resumed ones).
        seconds: wall time of the training itself (all sittings).
        interrupted: Ctrl-C stopped the run (the model is as trained so far).
        history: the records logged during the run (:func:`train`): ``{"epoch", "loss", terms...,
            monitors...}``.
        converged: the run ended before the requested epochs: L-BFGS met its tolerances, or ``stop``
            said so.
    """

    epochs: int  # epochs done in total (including resumed ones)
    seconds: float  # wall time of the training itself (all sittings)
    interrupted: bool
    history: list[dict] = field(default_factory=list)  # {"epoch", "loss", terms..., monitors...}
    #: the run ended before the requested epochs: L-BFGS met its tolerances, or ``stop`` said so
    converged: bool = False


class Stateful(Protocol):
    """What :func:`train` keeps in its checkpoint beside the model (``extra_state``): a thing with a state.

    ``state_dict()`` returns what :func:`write_checkpoint` can store; ``load_state_dict`` puts it
    back, raising ``KeyError``, ``TypeError``, ``ValueError``, ``RuntimeError`` or ``IndexError``
    when it does not fit (:func:`restore` then names the checkpoint).
    """

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict, /) -> object: ...


def resolve_device(name: str | None) -> torch.device:
    """The torch device of ``--device``: ``cpu``, ``cuda`` or None (cuda where available).

    Args:
        name: ``"cpu"``, ``"cuda"``, or None or ``"auto"``: CUDA where torch sees a device, else the CPU.

    Returns:
        The ``torch.device``.

    Raises:
        GGConvError: ``cuda`` is asked for but torch sees no CUDA device, or ``name`` is unknown.
    """
    import torch  # lazy: keeps torch out of `ggconv --help`

    if name in (None, "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise GGConvError("--device cuda asked for, but torch sees no CUDA device here")
    if name not in ("cpu", "cuda"):
        raise GGConvError(f"unknown device {name!r}; choose cpu or cuda")
    return torch.device(name)


OPTIMIZERS = ("adam", "lbfgs", "adam+lbfgs")
#: L-BFGS iterations per call of ``LBFGS.step`` (a progress, monitor and Ctrl-C point)
LBFGS_CHUNK = 25


def optimizer_schedule(optimizer: str, epochs: int, lbfgs_iters: int = 0) -> list[tuple[str, int]]:
    """The phases of a run, as ``(optimizer, epochs)`` pairs.

    ``adam`` for ``epochs`` steps, ``lbfgs`` for ``epochs`` iterations, or ``adam+lbfgs``:
    ``epochs`` Adam steps, then ``lbfgs_iters`` L-BFGS iterations.

    Args:
        optimizer: one of :data:`OPTIMIZERS`: ``"adam"``, ``"lbfgs"`` or ``"adam+lbfgs"``.
        epochs: the Adam steps, or the L-BFGS iterations of ``lbfgs``.
        lbfgs_iters: the L-BFGS iterations after Adam of ``adam+lbfgs`` (default 0; the other
            optimizers only check that it is >= 0).

    Returns:
        ``[("adam", epochs)]``, ``[("lbfgs", epochs)]`` or ``[("adam", epochs), ("lbfgs", lbfgs_iters)]``.

    Raises:
        GGConvError: ``optimizer`` is unknown, or ``epochs`` or ``lbfgs_iters`` is negative.
    """
    if optimizer not in OPTIMIZERS:
        raise GGConvError(f"unknown --optimizer {optimizer!r}; choose one of {', '.join(OPTIMIZERS)}")
    if epochs < 0 or lbfgs_iters < 0:
        raise GGConvError(f"the number of epochs must be >= 0, got {min(epochs, lbfgs_iters)}")
    if optimizer == "adam+lbfgs":
        return [("adam", epochs), ("lbfgs", lbfgs_iters)]
    return [(optimizer, epochs)]


def _make_optimizer(kind: str, params, lr: float, fused: bool = True) -> torch.optim.Optimizer:
    import torch  # lazy: keeps torch out of `ggconv --help`

    if kind == "adam":
        # fused: one kernel for all the parameters' updates instead of one per tensor
        return torch.optim.Adam(params, lr=lr, fused=True) if fused else torch.optim.Adam(params, lr=lr)
    # Strong-Wolfe line search: each iteration's step is accepted only with sufficient decrease,
    # so the learning rate plays no role. Tolerances far below float32 round-off: a run stops
    # early only where float64 progress has really ended.
    return torch.optim.LBFGS(
        params,
        lr=1.0,
        max_iter=LBFGS_CHUNK,
        max_eval=10 * LBFGS_CHUNK,
        history_size=50,
        tolerance_grad=1e-14,
        tolerance_change=1e-16,
        line_search_fn="strong_wolfe",
    )


def train(
    model: torch.nn.Module,
    loss_fn: Callable[[], tuple[torch.Tensor, dict]],
    *,
    epochs: int,
    lr: float,
    optimizer: str = "adam",
    lbfgs_iters: int = 0,
    out_dir: Path | None = None,
    resume: bool = False,
    checkpoint_every: int = 500,
    monitor: Callable[[], dict] | None = None,
    monitor_every: int = 50,
    description: str = "training",
    progress: bool = True,
    config: dict | None = None,
    stop: Callable[[float, dict], bool] | None = None,
    on_stall: Callable[[int], bool] | None = None,
    fused: bool = True,
    after_step: Callable[[int, float, dict, float], dict | None] | None = None,
    extra_state: Mapping[str, Stateful] | None = None,
    checkpoint_name: str = CHECKPOINT_NAME,
    checkpoint_kind: str = "checkpoint",
) -> TrainResult:
    """Minimize ``loss_fn()`` over ``model``'s parameters by the phases of :func:`optimizer_schedule`.

    Adam (default betas) or L-BFGS with a strong-Wolfe line search, whose tolerances are far below
    float32's round-off (so the learning rate plays no role there). An "epoch" is one Adam step or
    one L-BFGS iteration; L-BFGS runs in chunks of at most :data:`LBFGS_CHUNK` iterations that end
    at the monitor and checkpoint points. L-BFGS ends the run early when it meets its tolerances
    (``TrainResult.converged``). Ctrl-C stops cleanly after the current epoch (a step is taken whole
    or not at all; an L-BFGS chunk goes back to its start), and with ``out_dir`` the checkpoint is
    written on the way out (docs/paper.md#precision for the float32 stall ``on_stall`` handles).

    A loop whose epoch is several steps (mini-batches) passes the steps as ``epochs``, lets
    ``loss_fn`` take the next batch, and moves on, validates and records in ``after_step``, which
    runs inside the step; what it keeps (the batch order, the best state so far) goes into the
    checkpoint through ``extra_state``, so that an interrupted run resumes to the same bytes.

    Args:
        model: the network; its parameters that require gradients are trained.
        loss_fn: returns the loss and a dict of floats (its terms).
        epochs: the Adam steps or L-BFGS iterations (the Adam steps of ``adam+lbfgs``).
        lr: Adam's learning rate, > 0.
        optimizer: ``"adam"`` (default), ``"lbfgs"`` or ``"adam+lbfgs"``.
        lbfgs_iters: the L-BFGS iterations after Adam of ``adam+lbfgs`` (default 0).
        out_dir: the run folder for the checkpoint ``checkpoint_name`` (default None: no
            checkpoints).
        resume: continue from the checkpoint in ``out_dir`` to the requested number of epochs
            (default False).
        checkpoint_every: epochs between checkpoints (default 500; 0: only at the end or on Ctrl-C).
        monitor: returns more floats (ER, EOR, ...), computed without gradients every
            ``monitor_every`` epochs, shown in the progress bar and kept in the history (default
            None: none).
        monitor_every: epochs between history records (default 50); Adam phases also record the
            first epoch of a sitting and the last one.
        description: the progress bar's label (default ``"training"``).
        progress: show the progress bar (default True).
        config: stored in the checkpoint; resuming with a different config is refused, since the
            result would mix two setups (default None: not checked).
        stop: (Adam phases) called with each step's loss and terms before the step is taken; when it
            returns True the run ends with the parameters that gave that loss (``converged``). Default
            None: no early stop.
        on_stall: (L-BFGS phases) called with the epoch where L-BFGS ends before the requested
            epochs — its tolerances are far below float32's round-off, so in float32 that is a stall
            rather than a minimum: when it returns True (it has, say, moved the model to float64) the
            run goes on with a fresh L-BFGS. Default None: the run ends there.
        fused: Adam's fused implementation, one kernel for all parameters (default True); False:
            torch's default Adam, whose round-off differs.
        after_step: (``optimizer="adam"`` only) called after each step, inside it (Ctrl-C waits for
            it, so what it changes is saved with the step), with the steps done, the step's loss
            (before the step), its terms and the training's seconds so far (all sittings); a dict
            it returns is the history record of that step, shown in the progress bar. With it the
            history holds its records only (``monitor`` and ``monitor_every`` are not used).
            Default None.
        extra_state: more state for the checkpoint, by name: each value's ``state_dict()`` is
            saved with the model and, on resume, given back to its ``load_state_dict`` (a value
            that does not fit is refused as the model's is). Default None: none.
        checkpoint_name: the checkpoint's file name in ``out_dir`` (default
            :data:`CHECKPOINT_NAME`).
        checkpoint_kind: its :mod:`ggconv.serialization` kind (default ``"checkpoint"``).

    Returns:
        The :class:`TrainResult`: epochs done in total, seconds, whether Ctrl-C interrupted it, the
            history and whether it converged.

    Raises:
        GGConvError: the optimizer or an epoch count is invalid, ``lr`` is not positive, the run
            cannot be resumed (no ``out_dir``, no checkpoint, other options, or a checkpoint that does
            not fit the model or ``extra_state``), or the loss or the parameters became non-finite.
        ValueError: ``after_step`` with an L-BFGS optimizer.
    """
    import torch  # lazy: keeps torch out of `ggconv --help`

    phases = optimizer_schedule(optimizer, epochs, lbfgs_iters)
    if not lr > 0:
        raise GGConvError(f"the learning rate must be positive, got {lr}")
    if after_step is not None and optimizer != "adam":
        raise ValueError(f"after_step needs optimizer 'adam', not {optimizer!r}")
    ends = [sum(n for _, n in phases[: i + 1]) for i in range(len(phases))]
    total = ends[-1]
    params = [p for p in model.parameters() if p.requires_grad]
    start, seconds, history, converged, saved_optimizer = 0, 0.0, [], False, None
    checkpoint = out_dir / checkpoint_name if out_dir is not None else None
    if resume:
        if out_dir is None:
            raise GGConvError("nothing to resume: no output folder")
        state = read_checkpoint(out_dir, checkpoint_name, checkpoint_kind)
        if config is not None:
            check_resume_config(out_dir, state.get("config"), config)

        def load() -> None:
            nonlocal start, seconds, history, converged, saved_optimizer
            model.load_state_dict(state["model"])
            start, seconds, history = int(state["epoch"]), float(state["seconds"]), list(state["history"])
            # a converged L-BFGS run asked for no more iterations stays finished
            converged = bool(state.get("converged", False)) and start >= total
            saved_optimizer = (state.get("phase", 0), state["optimizer"])
            check_optimizer_state(saved_optimizer[1], params)
            torch.set_rng_state(state["rng"])
            for name, value in (extra_state or {}).items():
                value.load_state_dict(state["extra"][name])

        restore(out_dir, checkpoint_name, load)

    phase = next((i for i, end in enumerate(ends) if start < end), len(phases) - 1)
    opt = _make_optimizer(phases[phase][0], params, lr, fused)
    if (
        out_dir is not None
        and saved_optimizer is not None
        and saved_optimizer[0] == phase
        and phases[phase][1] > 0
    ):
        restore(out_dir, checkpoint_name, lambda: opt.load_state_dict(saved_optimizer[1]))

    def save(epoch: int, elapsed: float) -> None:
        if checkpoint is None:
            return
        extra = {} if extra_state is None else {"extra": {k: v.state_dict() for k, v in extra_state.items()}}
        write_checkpoint(
            checkpoint,
            {
                "model": model.state_dict(),
                "optimizer": opt.state_dict(),
                "phase": phase,
                "epoch": epoch,
                "seconds": elapsed,
                "history": history,
                "rng": torch.get_rng_state(),
                "config": config,
                "converged": converged,
                **extra,
            },
            checkpoint_kind,
        )

    def evaluate() -> tuple[torch.Tensor, dict]:
        try:
            loss, terms = loss_fn()
        except RuntimeError:  # e.g. an SVD of a non-finite output: say why, not where
            if all(bool(torch.isfinite(p).all()) for p in params):
                raise
            raise GGConvError(
                f"the parameters became non-finite at epoch {epoch + 1}; try a smaller learning rate"
            ) from None
        if not torch.isfinite(loss):
            raise GGConvError(
                f"the loss became {float(loss.detach())} at epoch {epoch + 1}; try a smaller learning rate"
            )
        return loss, terms

    def closure():
        opt.zero_grad(set_to_none=True)
        loss, _ = evaluate()
        loss.backward()
        return loss

    def log(loss: float, terms: dict) -> None:
        record = {"epoch": epoch, "loss": loss, **terms}
        if monitor is not None:
            with torch.no_grad():
                record.update(monitor())
        keep(record)

    def keep(record: dict) -> None:
        history.append(record)
        bar.set_postfix({k: f"{v:.3g}" for k, v in record.items() if k != "epoch"}, refresh=False)

    bar = _progress(start, total, description, progress)
    epoch, interrupted, t0 = start, False, time.perf_counter()
    with _StepGuard() as guard:
        try:
            while epoch < total and not converged:
                if epoch >= ends[phase]:
                    phase += 1
                    opt = _make_optimizer(phases[phase][0], params, lr, fused)
                    continue
                if phases[phase][0] == "adam":
                    opt.zero_grad(set_to_none=True)
                    loss, terms = evaluate()
                    if stop is not None and stop(float(loss.detach()), terms):
                        converged = True
                        if after_step is None:
                            log(float(loss.detach()), terms)
                        break
                    with guard.step():  # a step is whole or not taken: a resumed run stays exact
                        loss.backward()
                        opt.step()
                        epoch += 1
                        if after_step is not None:
                            elapsed = seconds + time.perf_counter() - t0
                            record = after_step(epoch, float(loss.detach()), terms, elapsed)
                            if record is not None:
                                keep(record)
                    bar.update(1)
                    if after_step is None and (
                        epoch % monitor_every == 0 or epoch == total or epoch == start + 1
                    ):
                        log(float(loss.detach()), terms)
                else:
                    # up to the next monitor / checkpoint point; on Ctrl-C the run goes back to the
                    # chunk's start (a line search may have left the parameters at a trial point)
                    stops = [ends[phase], (epoch // monitor_every + 1) * monitor_every, epoch + LBFGS_CHUNK]
                    if checkpoint_every:
                        stops.append((epoch // checkpoint_every + 1) * checkpoint_every)
                    chunk = min(stops) - epoch
                    snapshot = copy.deepcopy((model.state_dict(), opt.state_dict()))
                    state = opt.state[params[0]]
                    before = (state.get("n_iter", 0), state.get("func_evals", 0))
                    opt.param_groups[0].update(max_iter=chunk, max_eval=10 * chunk)
                    try:
                        opt.step(closure)
                    except KeyboardInterrupt:
                        model.load_state_dict(snapshot[0])
                        opt.load_state_dict(snapshot[1])
                        raise
                    state = opt.state[params[0]]
                    done = state["n_iter"] - before[0]
                    converged = done < chunk and state["func_evals"] - before[1] < 10 * chunk
                    epoch += done
                    if converged and on_stall is not None and on_stall(epoch):
                        converged = False
                        opt = _make_optimizer("lbfgs", params, lr)
                    bar.update(done)
                    with torch.no_grad():
                        loss, terms = evaluate()
                    log(float(loss), terms)
                if checkpoint_every and epoch % checkpoint_every == 0 and epoch < total:
                    save(epoch, seconds + time.perf_counter() - t0)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            bar.close()
    seconds += time.perf_counter() - t0
    if interrupted or epoch > start:
        save(epoch, seconds)
    return TrainResult(epoch, seconds, interrupted, history, converged)


class _StepGuard:
    """While installed, SIGINT and SIGTERM that arrive inside a :meth:`step` block are held until
    the block ends, then go to the handlers they had (elsewhere they go there at once).

    Ctrl-C inside ``opt.step()`` would leave some parameters stepped and others not, and the
    checkpoint written on the way out would resume to a different run. Only the main thread can
    set handlers; elsewhere the guard does nothing."""

    _SIGNALS = ("SIGINT", "SIGTERM")

    def __init__(self):
        self.in_step, self.pending, self.previous = False, None, {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for name in self._SIGNALS:
                sig = getattr(signal, name)
                self.previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc):
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)

    def _handle(self, signum, frame):
        if self.in_step:
            self.pending = signum
        else:
            self._deliver(signum)

    def _deliver(self, signum):
        handler = self.previous.get(signum, signal.default_int_handler)
        if callable(handler):
            handler(signum, None)
        elif handler != signal.SIG_IGN:
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def step(self):
        self.in_step = True
        try:
            yield
        finally:
            self.in_step = False
        if self.pending is not None:
            signum, self.pending = self.pending, None
            self._deliver(signum)


def _progress(start: int, total: int, description: str, enabled: bool):
    return tqdm(
        total=total,
        initial=start,
        desc=description,
        unit="epoch",
        disable=not enabled,
        dynamic_ncols=True,
        mininterval=0.5,
        leave=False,
    )
