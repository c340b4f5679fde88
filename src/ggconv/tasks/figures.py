"""The paper's figures as the task commands write them (PNG files in the output folder)."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from .._files import atomic_write
from ..render import render_fields, save_png


def _pyplot():
    matplotlib.use("Agg")
    return plt


def _save(fig, path: Path) -> None:
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=120, bbox_inches="tight")
    _pyplot().close(fig)


def eigenvalue_plot(path: Path, learned: np.ndarray, lanczos: np.ndarray, mesh_name: str) -> None:
    """Fig. 2: learned Rayleigh quotients (red diamonds) against the first Ne Lanczos eigenvalues.

    The Lanczos eigenvalues are blue dots; both are plotted ascending, against their index, on a
    log scale where all are positive. The PNG is written atomically.

    Args:
        path: the PNG file to write.
        learned: the learned Rayleigh quotients, sorted.
        lanczos: the first Ne eigenvalues (as many as ``learned``).
        mesh_name: the mesh's name, for the title.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    index = np.arange(1, len(learned) + 1)
    ax.plot(index, lanczos, "o", color="tab:blue", label=f"first {len(lanczos)} eigenvalues (Lanczos)")
    ax.plot(index, learned, "D", color="tab:red", label="G-GNN (Rayleigh quotients)")
    if np.all(np.concatenate([learned, lanczos]) > 0):
        ax.set_yscale("log")
    ax.set_xlabel("index")
    ax.set_ylabel("eigenvalue of L")
    ax.set_title(f"{mesh_name}: learned vs. Lanczos eigenvalues")
    ax.legend()
    _save(fig, path)


def loss_plot(path: Path, history: list[dict]) -> None:
    """The loss (59) and the monitored ER/EOR against the epoch (log scale).

    A curve is drawn for each of ``loss``, ``L1``, ``L2``, ``L3``, ``ER``, ``EOR`` that every epoch
    records with a positive value; an empty history writes nothing.

    Args:
        path: the PNG file to write.
        history: one dict per recorded epoch (``epoch`` and the values), as training records it.
    """
    if not history:
        return
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    epochs = [h["epoch"] for h in history]
    for key in ("loss", "L1", "L2", "L3", "ER", "EOR"):
        values = [h.get(key) for h in history]
        if all(v is not None and v > 0 for v in values):
            ax.plot(epochs, values, label=key)
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.legend()
    _save(fig, path)


def eigenfunction_grid(path: Path, mesh, basis: np.ndarray, eigenvalues: np.ndarray, drawn: str = "") -> bool:
    """Fig. 3: every function in false colours (blue < 0 < red) on the mesh, one grid image.

    Each panel (256 x 256) is captioned with the function's index, what is drawn and its Rayleigh
    quotient.

    Args:
        path: the PNG file to write.
        mesh (ggconv.mesh.Mesh): the mesh the functions live on.
        basis: (n_v, Ne) the functions drawn, one per column.
        eigenvalues: their Rayleigh quotients, one per column (for the captions).
        drawn: what the columns are, for the captions (e.g. ``"psi = D^-1/2 phi"``; default: nothing).

    Returns:
        True: the picture was written (ggconv.render's dependencies are required ones).
    """
    label = f" {drawn}," if drawn else ""
    captions = [f"{j}:{label} R = {value:.3g}" for j, value in enumerate(eigenvalues)]
    save_png(path, render_fields(mesh, basis, captions=captions, colormap="diverging", size=(256, 256)))
    return True
