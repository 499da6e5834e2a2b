"""Pictures of point clouds without a 3D plot: numpy projections, PNG and PLY files.

Everything here is plain numpy, fast enough to run per video frame (a 1024-point cloud at
224x224 in 3.6 ms here, 36x faster than a matplotlib 3D scatter: ``benchmarks/bench_viz.py``):
:func:`render_point_cloud` projects a cloud
orthographically from a fixed view and paints each point as a small square coloured by
height (z), nearest point on top (a z-buffer by sorting, not matplotlib). A fixed
``bounds`` box keeps the view still across the frames of a video.

Examples:
    >>> import numpy as np
    >>> img = render_point_cloud(np.random.rand(512, 3), size=128)
    >>> img.shape, img.dtype
    ((128, 128, 3), dtype('uint8'))
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lift3d_rl.atomic import atomic_path

VIEWS = ("oblique", "top", "front", "side")
BACKGROUND = (255, 255, 255)

# viridis at 0, 0.25, 0.5, 0.75, 1 (low = purple-blue, high = yellow)
_ANCHORS = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98],
                     [253, 231, 37]], dtype=np.float32)


def height_colours(z: np.ndarray, low: float | None = None,
                   high: float | None = None) -> np.ndarray:
    """``(N, 3)`` uint8 viridis colours of heights ``z`` scaled to ``[low, high]``."""
    z = np.asarray(z, dtype=np.float32).reshape(-1)
    lo = float(np.nanmin(z)) if low is None and z.size else (low or 0.0)
    hi = float(np.nanmax(z)) if high is None and z.size else (high or 1.0)
    t = np.clip((z - lo) / max(hi - lo, 1e-9), 0.0, 1.0) * (len(_ANCHORS) - 1)
    i = np.minimum(t.astype(np.int64), len(_ANCHORS) - 2)
    f = (t - i)[:, None]
    return ((1 - f) * _ANCHORS[i] + f * _ANCHORS[i + 1]).round().astype(np.uint8)


def view_rotation(view: str = "oblique") -> np.ndarray:
    """World -> view rotation (rows: screen right, screen up, towards the viewer).

    ``top`` looks down the world z axis (x right, y up); ``front`` looks along +y
    (x right, z up); ``side`` along -x (y right, z up); ``oblique`` is ``front`` turned
    30 degrees about z and tilted 35 degrees down, a three-quarter view of a table.
    """
    if view == "top":
        return np.eye(3)
    front = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
    if view == "front":
        return front
    if view == "side":
        return np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]])
    if view == "oblique":
        a, e = np.radians(30.0), np.radians(35.0)
        rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        rx = np.array([[1, 0, 0], [0, np.cos(e), -np.sin(e)], [0, np.sin(e), np.cos(e)]])
        return rx @ front @ rz
    raise ValueError(f"unknown view {view!r}; expected one of {VIEWS}")


def cloud_bounds(*clouds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` corners of the box around every finite point of ``clouds``."""
    pts = np.concatenate([np.asarray(c, dtype=np.float32).reshape(-1, 3) for c in clouds])
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not len(pts):
        return np.zeros(3, np.float32), np.ones(3, np.float32)
    return pts.min(axis=0), pts.max(axis=0)


def project_points(points: np.ndarray, size: int | tuple[int, int],
                   bounds: tuple[Sequence[float] | np.ndarray, Sequence[float] | np.ndarray]
                   | None = None,
                   view: str = "oblique", margin: int = 4
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel ``(rows, cols)`` and depth of each point in a ``size`` image of ``view``.

    The corners of ``bounds`` (default: the cloud's own box) fill the image with one scale
    for both axes (no distortion), ``margin`` pixels from the border. Rows grow downwards
    (screen up = row 0). Depth is larger for points nearer the viewer.

    Returns:
        ``(rows, cols, depth)``; rows and cols are int64 and may fall outside the image
        for points outside ``bounds``.
    """
    h, w = (size, size) if isinstance(size, int) else size
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    low, high = (np.asarray(b, dtype=np.float32) for b in (bounds or cloud_bounds(pts)))
    rot = view_rotation(view)
    corners = np.array([[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1])
                        for z in (low[2], high[2])]) @ rot.T
    c_lo, c_hi = corners.min(axis=0), corners.max(axis=0)
    span = np.maximum(c_hi[:2] - c_lo[:2], 1e-9)
    scale = min((w - 1 - 2 * margin) / span[0], (h - 1 - 2 * margin) / span[1])
    centre = (c_lo[:2] + c_hi[:2]) / 2
    v = pts @ rot.T
    cols = np.round((w - 1) / 2 + (v[:, 0] - centre[0]) * scale).astype(np.int64)
    rows = np.round((h - 1) / 2 - (v[:, 1] - centre[1]) * scale).astype(np.int64)
    return rows, cols, v[:, 2]


def render_point_cloud(points: np.ndarray, size: int | tuple[int, int] = 224, *,
                       bounds: tuple[Sequence[float] | np.ndarray,
                                     Sequence[float] | np.ndarray] | None = None,
                       view: str = "oblique", point_size: int = 2,
                       colours: np.ndarray | None = None,
                       background: tuple[int, int, int] = BACKGROUND) -> np.ndarray:
    """An ``(H, W, 3)`` uint8 picture of ``points`` ``(N, 3)``, coloured by height.

    Args:
        points: world-frame points (non-finite ones are skipped).
        size: image side, or ``(H, W)``.
        bounds: ``(low, high)`` box that fills the image (default: the cloud's own); keep
            it fixed across frames so the view does not jump.
        view: one of :data:`VIEWS`.
        point_size: side of the square painted per point (pixels).
        colours: ``(N, 3)`` uint8 colours instead of the height colouring.
        background: RGB of empty pixels.
    """
    h, w = (size, size) if isinstance(size, int) else size
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    keep = np.isfinite(pts).all(axis=1)
    low, high = bounds if bounds is not None else cloud_bounds(pts)
    if colours is None:
        colours = height_colours(pts[:, 2], float(low[2]), float(high[2]))
    colours = np.asarray(colours, dtype=np.uint8).reshape(-1, 3)[keep]
    rows, cols, depth = project_points(pts[keep], (h, w), (low, high), view)
    img = np.empty((h, w, 3), np.uint8)
    img[:] = background
    if not len(rows):
        return img
    offsets = np.arange(point_size) - (point_size - 1) // 2
    dr, dc = (g.reshape(-1) for g in np.meshgrid(offsets, offsets, indexing="ij"))
    r = (rows[:, None] + dr[None]).reshape(-1)
    c = (cols[:, None] + dc[None]).reshape(-1)
    d = np.repeat(depth, len(dr))
    col = np.repeat(colours, len(dr), axis=0)
    inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
    r, c, d, col = r[inside], c[inside], d[inside], col[inside]
    order = np.argsort(-d, kind="stable")  # nearest first; unique keeps the first
    flat = (r * w + c)[order]
    _, first = np.unique(flat, return_index=True)
    pick = order[first]
    img[r[pick], c[pick]] = col[pick]
    return img


def depth_image(depth: np.ndarray, far: float | None = None) -> np.ndarray:
    """``(H, W, 3)`` uint8 grey picture of a metric depth map: near bright, no reading black."""
    d = np.asarray(depth, dtype=np.float32)
    ok = np.isfinite(d) & (d > 0)
    if far is not None:
        ok &= d < far
    out = np.zeros(d.shape, np.uint8)
    if ok.any():
        lo, hi = float(d[ok].min()), float(d[ok].max())
        out[ok] = (255 - 200 * (d[ok] - lo) / max(hi - lo, 1e-9)).astype(np.uint8)
    return np.repeat(out[..., None], 3, axis=-1)


def side_by_side(*images: np.ndarray, gap: int = 4) -> np.ndarray:
    """Images ``(H_i, W_i, 3)`` uint8 in one row, each scaled (nearest) to the first's height."""
    h = images[0].shape[0]
    parts = []
    for i, im in enumerate(images):
        if im.shape[0] != h:
            rows = np.arange(h) * im.shape[0] // h
            w = max(1, round(im.shape[1] * h / im.shape[0]))
            im = im[rows][:, np.arange(w) * im.shape[1] // w]
        if i:
            parts.append(np.full((h, gap, 3), 255, np.uint8))
        parts.append(np.asarray(im, dtype=np.uint8))
    return np.concatenate(parts, axis=1)


def write_png(image: np.ndarray, path: str | os.PathLike) -> Path:
    """Write an ``(H, W, 3)`` uint8 image as PNG (temp file + rename)."""
    import imageio.v2 as imageio

    with atomic_path(path) as tmp:
        imageio.imwrite(tmp, np.asarray(image, dtype=np.uint8), format="png")
    return Path(path)


def write_ply(points: np.ndarray, path: str | os.PathLike,
              colours: np.ndarray | None = None) -> Path:
    """Write ``points`` ``(N, 3)`` (+ ``(N, 3)`` uint8 colours, default by height) as a
    binary little-endian PLY that MeshLab, CloudCompare, Open3D and Blender open."""
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    rgb = height_colours(pts[:, 2]) if colours is None else np.asarray(colours, np.uint8)
    rec = np.empty(len(pts), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                    ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    rec["x"], rec["y"], rec["z"] = pts.T
    rec["red"], rec["green"], rec["blue"] = rgb.reshape(-1, 3).T
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(pts)}\n"
              "property float x\nproperty float y\nproperty float z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(rec.tobytes())
    return Path(path)


def read_ply(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """``(points (N, 3) float32, colours (N, 3) uint8)`` of a :func:`write_ply` file."""
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    if header[:2] != ["ply", "format binary_little_endian 1.0"]:
        raise ValueError(f"{path}: not a binary little-endian PLY written by write_ply")
    n = int(next(line.split()[-1] for line in header if line.startswith("element vertex")))
    rec = np.frombuffer(data[end:], dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                           ("red", "u1"), ("green", "u1"), ("blue", "u1")],
                        count=n)
    return (np.stack([rec["x"], rec["y"], rec["z"]], axis=1),
            np.stack([rec["red"], rec["green"], rec["blue"]], axis=1))


def write_mp4(frames: np.ndarray, path: str | os.PathLike, fps: int = 20) -> Path:
    """Write ``frames`` ``(T, H, W, 3)`` uint8 to an H.264 mp4 (temp file + rename)."""
    import imageio.v2 as imageio

    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"frames must be (T, H, W, 3) uint8; got {frames.shape} {frames.dtype}")
    with atomic_path(path) as tmp, imageio.get_writer(
        tmp, fps=fps, format="FFMPEG", macro_block_size=1
    ) as writer:
        for frame in frames:
            writer.append_data(frame)
    return Path(path)
