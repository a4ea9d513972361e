"""Episode videos: label frames, tile episodes, write MP4, show them in a notebook.

Frames are (H, W, 3) uint8 arrays, upright (row 0 at the top), as :func:`dp_lab.sim.rollout.run_rollout`
returns them. Nothing here knows about robosuite. MP4s are written with mediapy through the ffmpeg
binary that ships with ``imageio-ffmpeg``, so no system ffmpeg is needed.
"""

from __future__ import annotations

import contextlib
import errno
import itertools
import os
from pathlib import Path
from typing import Iterable, Iterator, Sequence

import numpy as np

__all__ = ["overlay", "grid", "video_output", "write_mp4", "read_mp4", "show"]

GREEN, RED, GREY = (40, 200, 60), (220, 40, 40), (150, 150, 150)


def _as_frames(frames, where: str) -> list[np.ndarray]:
    frames = [np.asarray(f) for f in frames]
    if not frames:
        raise ValueError(f"{where}: no frames.")
    shape = frames[0].shape
    for i, f in enumerate(frames):
        if f.dtype != np.uint8 or f.ndim != 3 or f.shape[2] != 3 or f.shape != shape:
            raise ValueError(f"{where}: frame {i} is {f.dtype} {f.shape}; every frame must be uint8 (H, W, 3) "
                             f"with the shape of frame 0, {shape}.")
    return frames


def overlay(frames: Sequence[np.ndarray], text: str = "", ok: bool | None = None, border: int | None = None,
            font_size: int | None = None) -> list[np.ndarray]:
    """New frames with a coloured border (green ``ok=True``, red ``False``, none for ``None``) and ``text``
    (one or more lines) in the top-left corner, in PIL's default font on a dark box.

    ``border`` and ``font_size`` are in pixels; defaults ``max(2, W // 40)`` and ``max(10, W // 20)``
    (10 px at 128 wide, 12 at 256). The input frames are not changed.
    """
    from PIL import Image, ImageDraw, ImageFont

    frames = _as_frames(frames, "overlay")
    h, w = frames[0].shape[:2]
    b = max(2, w // 40) if border is None else int(border)
    colour = None if ok is None else (GREEN if ok else RED)
    label = None
    if text:  # draw the label once, paste it into every frame
        font = ImageFont.load_default(size=max(10, w // 20) if font_size is None else font_size)
        probe = ImageDraw.Draw(Image.new("RGB", (1, 1)))
        x0, y0, x1, y1 = probe.textbbox((0, 0), text, font=font)
        lw, lh = min(x1 - x0 + 4, w - 2 * b), min(y1 - y0 + 4, h - 2 * b)
        img = Image.new("RGB", (x1 - x0 + 4, y1 - y0 + 4), (0, 0, 0))
        ImageDraw.Draw(img).text((2 - x0, 2 - y0), text, fill=(255, 255, 255), font=font)
        label = np.asarray(img)[:lh, :lw]
    out = []
    for f in frames:
        f = f.copy()
        if label is not None:
            region = f[b:b + label.shape[0], b:b + label.shape[1]]
            region[:] = (0.35 * region + label).clip(0, 255).astype(np.uint8)  # dark box, white text
        if colour is not None and b > 0:
            f[:b], f[-b:], f[:, :b], f[:, -b:] = colour, colour, colour, colour
        out.append(f)
    return out


def grid(videos: Sequence[Sequence[np.ndarray]], ncols: int | None = None, pad: int = 2) -> list[np.ndarray]:
    """Tile several episodes into one video, row by row; shorter ones hold their last frame.

    Every episode must have the same frame size. Empty cells (when ``len(videos)`` is not a multiple of
    ``ncols``) are black; ``pad`` black pixels separate the cells. Returns
    ``max(len(v) for v in videos)`` frames of (rows * (H + pad) - pad, ncols * (W + pad) - pad, 3).
    """
    videos = [_as_frames(v, f"grid: video {i}") for i, v in enumerate(videos)]
    if not videos:
        raise ValueError("grid: no videos.")
    shape = videos[0][0].shape
    for i, v in enumerate(videos):
        if v[0].shape != shape:
            raise ValueError(f"grid: video {i} has frames {v[0].shape}, video 0 has {shape}; resize them to one size.")
    ncols = min(len(videos), ncols or int(np.ceil(np.sqrt(len(videos)))))
    if ncols < 1:
        raise ValueError(f"grid: ncols must be >= 1, got {ncols}.")
    nrows = -(-len(videos) // ncols)
    h, w = shape[:2]
    length = max(len(v) for v in videos)
    out = []
    for t in range(length):
        canvas = np.zeros((nrows * (h + pad) - pad, ncols * (w + pad) - pad, 3), np.uint8)
        for i, v in enumerate(videos):
            r, c = divmod(i, ncols)
            canvas[r * (h + pad):r * (h + pad) + h, c * (w + pad):c * (w + pad) + w] = v[min(t, len(v) - 1)]
        out.append(canvas)
    return out


def _mediapy():
    import imageio_ffmpeg
    import mediapy

    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())
    return mediapy


def video_output(path, overwrite: bool = False, reads=()):
    """The checked output for an .mp4 (see :mod:`dp_lab.safety`): make it before the work that films."""
    from .. import safety

    if isinstance(path, safety.Output):
        return safety.as_output(path, "video")
    if Path(path).suffix.lower() != ".mp4":
        raise ValueError(f"write_mp4: {path} should end in .mp4.")
    return safety.Output(path, "video", overwrite=overwrite, reads=reads)


def write_mp4(path, frames: Iterable[np.ndarray], fps: int = 20, overwrite: bool = False) -> Path:
    """Write ``frames`` (any iterable, e.g. a generator) to ``path``, an .mp4 (H.264, yuv420p).

    Complete or not at all: frames stream to a temporary file beside ``path``, which is renamed into
    place once ffmpeg has finished. An existing ``path`` is replaced only with ``overwrite`` and only
    if it is a video dp_lab wrote (``path`` may also be a checked :func:`video_output`). On any error,
    a bad frame or an exception from the generator half-way included, the temporary file is removed
    and ``path`` is untouched. Frames with an odd height or width get one black row or column, so
    every player can show them. Returns the path.
    """
    from .. import safety

    out = video_output(path, overwrite)
    if fps <= 0:
        raise ValueError(f"write_mp4: fps must be > 0, got {fps}.")
    media = _mediapy()
    it = iter(frames)
    first = next(it, None)
    if first is None:
        raise ValueError("write_mp4: no frames.")
    first = _as_frames([first], "write_mp4")[0]
    shape = first.shape
    h, w = shape[:2]
    pad = ((0, h % 2), (0, w % 2), (0, 0))
    with out.write() as tmp, _disk_errors(tmp):
        with media.VideoWriter(tmp, shape=(h + h % 2, w + w % 2), fps=fps,
                               ffmpeg_args=safety.mp4_args("video")) as writer:
            for i, f in enumerate(itertools.chain([first], it)):
                f = np.asarray(f)
                if f.dtype != np.uint8 or f.shape != shape:
                    raise ValueError(f"write_mp4: frame {i} is {f.dtype} {f.shape}; every frame must be uint8 "
                                     f"{shape} like frame 0.")
                writer.add_image(np.pad(f, pad) if h % 2 or w % 2 else f)
    return out.shown


@contextlib.contextmanager
def _disk_errors(tmp: Path) -> Iterator[None]:
    """ffmpeg's failure to write (mediapy raises it as a RuntimeError with ffmpeg's text) as the OSError
    it is, so a full disk reads as one: "No space left on device", not a traceback."""
    try:
        yield
    except RuntimeError as exc:
        for code in (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EIO):
            if os.strerror(code) in str(exc):
                raise OSError(code, os.strerror(code), str(tmp)) from None
        raise


def read_mp4(path: str | os.PathLike) -> np.ndarray:
    """(T, H, W, 3) uint8 frames of a video file.

    Read with ``imageio_ffmpeg.read_frames``, not ``mediapy.read_video``: mediapy 1.2.7 passes ffmpeg
    ``-vsync``, an option that the ffmpeg 9 inside imageio-ffmpeg 0.8.2 no longer has.
    """
    fps, frames = _read(path)
    return frames


def _read(path) -> tuple[float, np.ndarray]:
    import imageio_ffmpeg

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"read_mp4: no video at {path}.")
    gen = imageio_ffmpeg.read_frames(str(path), pix_fmt="rgb24")
    meta = next(gen)
    w, h = meta["size"]
    frames = [np.frombuffer(b, np.uint8).reshape(h, w, 3) for b in gen]
    return float(meta.get("fps") or 20), np.stack(frames) if frames else np.zeros((0, h, w, 3), np.uint8)


def show(frames_or_path, fps: int | None = None, title: str | None = None, width: int | None = None) -> None:
    """Show frames (or a video file) inline in a notebook.

    ``fps`` defaults to the file's own, or 20 for frames. Outside Jupyter, mediapy's display call only
    prints a placeholder line, so scripts that call this keep running.
    """
    media = _mediapy()
    if isinstance(frames_or_path, (str, os.PathLike)):
        file_fps, video = _read(frames_or_path)
        fps = fps or file_fps
    else:
        video = np.stack(_as_frames(frames_or_path, "show"))
    media.show_video(video, fps=fps or 20, title=title, width=width)
