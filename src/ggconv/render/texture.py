"""Textures: an image (path or array) sampled bilinearly, wrapping, at the UVs of the hit points."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, UnidentifiedImageError

from ..errors import GGConvError
from .raster import Hits


def load_texture(texture: Any) -> np.ndarray:
    """A texture image as float RGB in [0, 1], from a file or an array.

    A gray (H, W) image is repeated into three channels; an alpha channel is dropped; integer
    images are divided by 255, float ones clipped to [0, 1].

    Args:
        texture: an image path (read with PIL, converted to RGB) or an (H, W), (H, W, 3) or
            (H, W, 4) array.

    Returns:
        The (H, W, 3) float64 image.

    Raises:
        GGConvError: the file is missing or not a readable image, or the array is not an image of
            that shape (or has no pixels).
    """
    if isinstance(texture, (str, os.PathLike)):
        path = Path(texture)
        if not path.is_file():
            raise GGConvError(f"{path}: no such texture file")
        try:
            with Image.open(path) as img:
                arr = np.asarray(img.convert("RGB"))
        except (UnidentifiedImageError, OSError) as exc:
            raise GGConvError(f"{path}: cannot read the texture image ({exc})") from None
    else:
        arr = np.asarray(texture)
    if arr.ndim == 2:
        arr = np.repeat(arr[:, :, None], 3, axis=2)
    if arr.ndim != 3 or arr.shape[2] not in (3, 4) or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise GGConvError(f"a texture must be an (H, W, 3) image, got shape {arr.shape}")
    arr = arr[:, :, :3]
    if arr.dtype.kind in "ui":
        return arr.astype(np.float64) / 255.0
    return np.clip(arr.astype(np.float64), 0.0, 1.0)


def texture_colors(hits: Hits, corner_uvs: np.ndarray, tex: np.ndarray) -> np.ndarray:
    """The texture sampled bilinearly (wrapping) at the UVs interpolated at each hit.

    ``v = 0`` is the image's bottom row (UVs are taken modulo 1).

    Args:
        hits: the hit triangle and barycentric weights of each pixel.
        corner_uvs: (n_t, 3, 2) texture coordinates at each triangle corner.
        tex: the (H, W, 3) float texture of :func:`load_texture`.

    Returns:
        The (m, 3) float64 colours, one per hit.
    """
    uv = np.einsum("mk,mkd->md", hits.weights, corner_uvs[hits.triangle])
    th, tw = tex.shape[:2]
    x = np.mod(uv[:, 0], 1.0) * tw - 0.5
    y = (1.0 - np.mod(uv[:, 1], 1.0)) * th - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    x0 = x0.astype(np.int64) % tw
    y0 = y0.astype(np.int64) % th
    x1, y1 = (x0 + 1) % tw, (y0 + 1) % th
    return (tex[y0, x0] * (1 - fx) + tex[y0, x1] * fx) * (1 - fy) + (
        tex[y1, x0] * (1 - fx) + tex[y1, x1] * fx
    ) * fy
