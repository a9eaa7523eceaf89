"""The video files dreach writes: frames (RGB arrays) to a GIF (Pillow, one palette per frame,
unchanged pixels left transparent) or an MP4 (ffmpeg in a child process that dies with its
parent), each through a temporary file beside the target and a rename."""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import tempfile
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path

import imageio_ffmpeg
import numpy as np
from PIL import GifImagePlugin, Image

from ..exceptions import DreachError, OutputError
from .io import atomic_open, excerpt, temp_beside

GIF_CLEAR = 255  # palette index left free by the quantiser: "unchanged since the last frame"


def write_gif(frames: Iterator[np.ndarray], path: Path, fps: float,
              exact: tuple[tuple[int, int, int], ...] = ()) -> int:
    """Encode as a looping GIF, streamed to the file (memory does not grow with the clip): one
    palette taken from the first frame (and the colours ``exact``, kept exactly); each later frame
    is the box of pixels that changed, the unchanged ones inside it transparent."""
    first = next(frames, None)
    if first is None:
        raise DreachError("render: no frames to write")
    swatch = np.zeros((2 * len(exact), first.shape[1], 3), np.uint8)  # keep the overlay colours exact
    for j, colour in enumerate(exact):
        swatch[2 * j: 2 * j + 2] = colour
    palette = Image.fromarray(np.vstack([first, swatch])).quantize(
        colors=GIF_CLEAR, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    colours = palette.getpalette() or []
    colours = (colours + [0] * 768)[:768]

    def indexed(a: np.ndarray) -> np.ndarray:
        return np.asarray(Image.fromarray(a).quantize(palette=palette, dither=Image.Dither.NONE))

    def p_image(a: np.ndarray):
        im = Image.fromarray(a, "P")
        im.putpalette(colours)
        return im

    duration = round(1000.0 / fps)
    count = 0
    with atomic_open(path, "wb") as handle:
        prev = indexed(first)
        header, _ = GifImagePlugin.getheader(p_image(prev), info={"loop": 0, "duration": duration})
        handle.write(b"".join(header))
        handle.write(b"".join(GifImagePlugin.getdata(p_image(prev), duration=duration)))
        count = 1
        for frame in frames:
            cur = indexed(frame)
            changed = cur != prev
            rows, cols = np.flatnonzero(changed.any(axis=1)), np.flatnonzero(changed.any(axis=0))
            if len(rows):
                y0, y1, x0, x1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
                box = np.where(changed[y0:y1, x0:x1], cur[y0:y1, x0:x1], GIF_CLEAR).astype(np.uint8)
            else:  # an unchanged frame still counts (one clear pixel)
                y0 = x0 = 0
                box = np.full((1, 1), GIF_CLEAR, np.uint8)
            handle.write(b"".join(GifImagePlugin.getdata(
                p_image(box), offset=(int(x0), int(y0)), duration=duration, disposal=1,
                transparency=GIF_CLEAR)))
            prev = cur
            count += 1
        handle.write(b";")
    return count


MP4_CRF = 15  # libx264 quality (what imageio-ffmpeg's quality 7 meant)


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    """Linux: the kernel kills the child (ffmpeg) when dreach dies, even by SIGKILL."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG


def write_mp4(frames: Iterator[np.ndarray], path: Path, fps: float, size: tuple[int, int]) -> int:
    """Encode as H.264 MP4 (yuv420p, plays everywhere) with imageio-ffmpeg's bundled ffmpeg.

    ffmpeg writes a temporary file beside ``path``; only if it exits 0 is that file renamed over
    ``path`` (a full disk at the trailer leaves the old file). Its messages go to a log read back
    for the one-line error, never to the terminal; it dies with dreach.
    """
    rate = Fraction(fps).limit_denominator(1000)
    count = 0
    with temp_beside(path) as (fd, tmp), tempfile.TemporaryFile() as log:
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-nostats", "-loglevel", "error",
               "-y", "-f", "rawvideo", "-vcodec", "rawvideo", "-s", f"{size[0]}x{size[1]}",
               "-pix_fmt", "rgb24", "-r", f"{rate.numerator}/{rate.denominator}", "-i", "-",
               "-an", "-vcodec", "libx264", "-pix_fmt", "yuv420p", "-crf", str(MP4_CRF),
               "-f", "mp4", str(tmp)]
        try:
            proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                    stderr=log, preexec_fn=_die_with_parent)  # noqa: PLW1509
        except OSError as exc:
            raise OutputError(f"{path}: cannot start ffmpeg ({exc.strerror or exc})") from None
        try:
            try:
                for frame in frames:
                    proc.stdin.write(np.ascontiguousarray(frame, dtype=np.uint8).tobytes())
                    count += 1
                proc.stdin.close()
            except BrokenPipeError:  # ffmpeg stopped reading: its exit code and log say why
                pass
            code = proc.wait()
        except BaseException:
            proc.kill()
            proc.wait()
            raise
        if code != 0:
            log.seek(0)
            lines = [ln for ln in log.read(1 << 16).decode("utf-8", "replace").splitlines() if ln.strip()]
            why = lines[-1] if lines else f"exit code {code}"
            raise OutputError(f"{path}: ffmpeg failed ({excerpt(why.strip(), 100)}); nothing "
                              "replaced")
        os.fsync(fd)
    return count


