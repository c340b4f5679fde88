"""Colours of field values: the diverging (``bwr``), thresholded and sequential (viridis) colormaps,
as 256-entry tables of matplotlib's colormaps."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from matplotlib import colormaps

from .raster import Hits

COLORMAPS = ("diverging", "thresholded", "sequential")

_ZERO_GRAY = np.array([0.55, 0.55, 0.55])  # thresholded: |value| < threshold
_NAN_GRAY = np.array([0.25, 0.25, 0.25])
_RELATIVE_THRESHOLD = 1e-3

_LUTS: dict[str, np.ndarray] = {}


def colormap_lut(name: str) -> np.ndarray:
    """A 256-entry RGB table of a matplotlib colormap (colormaps only: no figure, no backend).

    Tables are computed once per name and kept.

    Args:
        name: a matplotlib colormap name (``"bwr"``, ``"viridis"``).

    Returns:
        The (256, 3) float RGB table, values in [0, 1].
    """
    if name not in _LUTS:
        _LUTS[name] = np.asarray(colormaps[name](np.linspace(0.0, 1.0, 256)))[:, :3]
    return _LUTS[name]


def apply_lut(lut: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Look up values in [0, 1] in a 256-entry table (nearest entry; NaN as 0, out of range clipped).

    Args:
        lut: the (256, 3) table of :func:`colormap_lut`.
        t: the values, any shape.

    Returns:
        The colours, of shape ``t.shape + (3,)``.
    """
    idx = np.clip(np.rint(np.nan_to_num(t, nan=0.0) * 255.0), 0, 255).astype(np.int64)
    return lut[idx]


@dataclass
class ColumnStyle:
    """The colour range of one field column (:func:`column_style`).

    Attributes:
        lo: the value drawn at the colormap's low end.
        hi: the value drawn at its high end.
        threshold: the absolute value below which ``thresholded`` draws gray; None for the other
            colormaps.
    """

    lo: float
    hi: float
    threshold: float | None


def column_style(values: np.ndarray, colormap: str, threshold: float | None) -> ColumnStyle:
    """The range (and threshold) one field column is drawn with, from its finite values.

    ``sequential``: ``[min, max]`` (widened to a unit interval where the column is constant;
    ``[0, 1]`` without finite values). ``diverging`` and ``thresholded``: ``[-m, m]`` with
    ``m = max |column|`` (1 where that is 0).

    Args:
        values: (n_v,) the column's values.
        colormap: ``"diverging"``, ``"thresholded"`` or ``"sequential"``.
        threshold: the absolute threshold of ``thresholded``; None: ``1e-3 * max |column|``.
            Ignored by the other colormaps.

    Returns:
        The column's :class:`ColumnStyle`.
    """
    finite = values[np.isfinite(values)]
    if colormap == "sequential":
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        if hi <= lo:
            lo, hi = lo - 0.5, lo + 0.5
        return ColumnStyle(lo, hi, None)
    m = float(np.abs(finite).max()) if finite.size else 0.0
    thr = None
    if colormap == "thresholded":
        thr = float(threshold) if threshold is not None else _RELATIVE_THRESHOLD * m
    if m <= 0:
        m = 1.0
    return ColumnStyle(-m, m, thr)


def field_colors(
    hits: Hits, triangles: np.ndarray, values: np.ndarray, colormap: str, style: ColumnStyle
) -> np.ndarray:
    """The colour of each hit pixel from the vertex values interpolated at the hit.

    ``sequential`` maps ``[lo, hi]`` to viridis, the others ``[-hi, hi]`` to ``bwr``. With a
    threshold, the vertices with ``|value| < threshold`` are marked, the mark is interpolated
    and pixels where it exceeds one half are gray. Pixels whose value is not finite are dark gray.

    Args:
        hits: the visible triangle and barycentric weights of each hit pixel.
        triangles: (n_t, 3) vertex indices of the triangles.
        values: (n_v,) the column's values.
        colormap: ``"diverging"``, ``"thresholded"`` or ``"sequential"``.
        style: the column's range and threshold (:func:`column_style`).

    Returns:
        The (m, 3) RGB colours in [0, 1], one per hit pixel.
    """
    corners = triangles[hits.triangle]
    vals = np.einsum("mk,mk->m", hits.weights, values[corners])
    if colormap == "sequential":
        rgb = apply_lut(colormap_lut("viridis"), (vals - style.lo) / (style.hi - style.lo))
    else:
        rgb = apply_lut(colormap_lut("bwr"), 0.5 + 0.5 * vals / style.hi)
    if style.threshold is not None:
        near_zero = (np.abs(values) < style.threshold).astype(np.float64)
        mask = np.einsum("mk,mk->m", hits.weights, near_zero[corners]) > 0.5
        rgb[mask] = _ZERO_GRAY
    rgb[~np.isfinite(vals)] = _NAN_GRAY
    return rgb
