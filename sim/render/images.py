"""PNG frames and GIF animations, written atomically (temp file + rename), no display needed."""
from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from crosshand.core.atomic import write_bytes_atomic
from crosshand.sim.render.colors import RenderInputError


def _check_image(image: np.ndarray, what: str = "image") -> np.ndarray:
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise RenderInputError(f"{what}: expected uint8 [H, W, 3], got {image.dtype} {image.shape}")
    return image


def save_png(path: str | os.PathLike, image: np.ndarray, compress_level: int = 4) -> Path:
    """Write an RGB image [H, W, 3] uint8 as PNG (atomically)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(_check_image(image)).save(buf, format="PNG", compress_level=compress_level)
    return write_bytes_atomic(path, buf.getvalue())


def read_image(path: str | os.PathLike) -> np.ndarray:
    """A PNG (or the first frame of a GIF) as RGB [H, W, 3] uint8."""
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB")).copy()


def gif_frame_count(path: str | os.PathLike) -> int:
    from PIL import Image

    with Image.open(path) as im:
        return int(getattr(im, "n_frames", 1))


def write_gif(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: float = 10.0, loop: int = 0) -> Path:
    """Write frames [H, W, 3] uint8 as an animated GIF (atomically), one GIF frame per input frame.

    One shared 255-colour palette (median cut over a sample of frames) keeps colours from
    flickering between frames. Pillow merges a frame identical to the previous one into a longer
    frame; to keep exactly one GIF frame per input (so frame i is simulation frame i), palette
    entry 255 duplicates the colour of a common entry and a repeated frame toggles one pixel
    between the two: visually identical, but a distinct frame.
    GIF timing has 10 ms resolution, so fps is rounded to a duration of whole centiseconds.
    """
    from PIL import Image

    if len(frames) == 0:
        raise RenderInputError("write_gif: no frames")
    if not fps > 0:
        raise RenderInputError(f"write_gif: fps must be > 0, got {fps}")
    frames = [_check_image(f, f"frame {i}") for i, f in enumerate(frames)]
    shape = frames[0].shape
    for i, f in enumerate(frames):
        if f.shape != shape:
            raise RenderInputError(f"write_gif: frame {i} has shape {f.shape}, frame 0 has {shape}")

    # Palette from up to 8 frames spread over the sequence, stacked vertically.
    sample = np.concatenate([frames[i] for i in np.linspace(0, len(frames) - 1, min(8, len(frames))).astype(int)])
    quantized = Image.fromarray(sample).quantize(colors=255, method=Image.Quantize.MEDIANCUT,
                                                 dither=Image.Dither.NONE)
    pal = list(quantized.getpalette()[:255 * 3])
    pal += [0] * (255 * 3 - len(pal))
    pal_img = Image.new("P", (1, 1))
    pal_img.putpalette(pal)

    indexed = [np.asarray(Image.fromarray(f).quantize(palette=pal_img, dither=Image.Dither.NONE)) for f in frames]
    common = int(np.bincount(indexed[0].ravel(), minlength=256).argmax())
    full_pal = pal + pal[3 * common:3 * common + 3]  # entry 255 = twin of `common`
    out_frames = []
    previous = None
    for idx in indexed:
        idx = idx.copy()
        if previous is not None and np.array_equal(idx, previous):
            spots = np.flatnonzero((idx.ravel() == common) | (idx.ravel() == 255))
            if len(spots):
                flat = idx.reshape(-1)
                flat[spots[0]] = 255 if flat[spots[0]] == common else common
        previous = idx
        im = Image.fromarray(idx, mode="P")
        im.putpalette(full_pal)
        out_frames.append(im)

    buf = io.BytesIO()
    duration_ms = max(10, int(round(100.0 / fps)) * 10)
    out_frames[0].save(buf, format="GIF", save_all=True, append_images=out_frames[1:], duration=duration_ms,
                       loop=loop, optimize=False, disposal=1)
    return write_bytes_atomic(path, buf.getvalue())


# Jobs of the sequence being rendered. Set before a fork-based pool starts, so workers inherit
# the point arrays instead of receiving them pickled (which cost more than the rendering).
_JOBS: list[tuple] = []


def _render_job(t: int) -> np.ndarray:
    from crosshand.sim.render.splat import render_frame

    points, colors, camera, style, radii, colorbar, title, png_path = _JOBS[t]
    frame = render_frame(points, colors, camera, style=style, radii=radii, colorbar=colorbar, title=title)
    if png_path is not None:
        save_png(png_path, frame)
    return frame


def render_sequence(point_sets: Sequence[np.ndarray], colors: Sequence[Any], camera, style=None,
                    radii: Sequence[float] | None = None, colorbar=None, titles: Sequence[str] | None = None,
                    png_dir: str | os.PathLike | None = None, gif_path: str | os.PathLike | None = None,
                    fps: float = 10.0, workers: int = 1) -> list[np.ndarray]:
    """Render T frames of several point sets; optionally write frame_0000.png... and a GIF.

    point_sets: per set an array [T, N_i, 3] (a static set, such as a floor grid, may be [N_i, 3]).
    colors: per set a colour spec for all frames, or an array [T, N_i, 3] of per-frame colours.
    Depth shading uses one depth range for the whole sequence (no flicker) unless style sets one.
    workers > 1 renders (and writes) frames in that many forked processes; where fork is not
    available it renders serially. Returns the frames [H, W, 3] uint8.
    """
    from crosshand.sim.render.splat import StyleConfig, _check_points

    style = style or StyleConfig()
    if len(point_sets) != len(colors):
        raise RenderInputError(f"{len(point_sets)} point sets but {len(colors)} colour specs")
    sets = [np.asarray(p) for p in point_sets]
    lengths = {p.shape[0] for p in sets if p.ndim == 3}
    if len(lengths) > 1:
        raise RenderInputError(f"point sets have different frame counts {sorted(lengths)}")
    if not lengths:
        raise RenderInputError("render_sequence: no set has a frame axis [T, N, 3]")
    T = lengths.pop()
    if titles is not None and len(titles) != T:
        raise RenderInputError(f"{len(titles)} titles for {T} frames")

    def frame_of(arr, t):
        return arr[t] if arr.ndim == 3 else arr

    if style.depth_range is None and style.depth_shading:
        depths = []
        for s, p in enumerate(sets):
            flat = _check_points(p.reshape(-1, 3), s)
            depths.append(camera.to_camera(flat)[:, 2])
        d = np.concatenate(depths)
        d = d[d > camera.near]
        if len(d):
            from dataclasses import replace

            style = replace(style, depth_range=(float(d.min()), float(d.max())))

    def color_of(spec, t):
        if not isinstance(spec, str):
            arr = np.asarray(spec)
            if arr.ndim == 3:
                if arr.shape[0] != T:
                    raise RenderInputError(f"per-frame colours have {arr.shape[0]} frames, points have {T}")
                return arr[t]
        return spec

    png_dir = None if png_dir is None else Path(png_dir)
    jobs = [([frame_of(p, t) for p in sets], [color_of(c, t) for c in colors], camera, style, radii, colorbar,
             None if titles is None else titles[t], None if png_dir is None else png_dir / f"frame_{t:04d}.png")
            for t in range(T)]
    global _JOBS
    _JOBS = jobs
    try:
        import multiprocessing as mp

        if workers > 1 and T > 1 and "fork" in mp.get_all_start_methods():
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork")) as pool:
                frames = list(pool.map(_render_job, range(T), chunksize=max(1, T // (4 * workers))))
        else:  # no fork (Windows, macOS spawn default): serial
            frames = [_render_job(t) for t in range(T)]
    finally:
        _JOBS = []
    if gif_path is not None:
        write_gif(frames, gif_path, fps=fps)
    return frames
