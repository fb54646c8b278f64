"""Video encoding: frames go through a bounded queue to a writer thread (imageio).

``.mp4`` is H.264 through ffmpeg with a fast preset (:data:`X264_PARAMS`), as encoding runs
beside the renderer on the same cores; ``.gif`` goes through Pillow.
"""

from __future__ import annotations

import queue
import threading
from pathlib import Path

import numpy as np

from twin.video import VideoError

X264_PARAMS = ("-preset", "veryfast")  # half the encoder CPU time of "medium", same CRF


class FrameSink:
    """Encodes frames in a writer thread fed through a bounded queue."""

    def __init__(self, path: Path, fps: float, maxsize: int = 8) -> None:
        """Opens the encoder for ``path`` (``.mp4``: H.264 via ffmpeg; ``.gif``: Pillow).

        H.264 uses :data:`X264_PARAMS`: encoding runs beside the renderer on the same cores.
        """
        import imageio.v2 as iio

        if path.suffix.lower() == ".gif":
            self._writer = iio.get_writer(path, format="GIF", mode="I",
                                          duration=1000.0 / fps, loop=0)
        else:
            self._writer = iio.get_writer(path, format="FFMPEG", mode="I", fps=fps,
                                          codec="libx264", pixelformat="yuv420p",
                                          macro_block_size=2, ffmpeg_log_level="error",
                                          output_params=list(X264_PARAMS))
        self._queue: queue.Queue[np.ndarray | None] = queue.Queue(maxsize)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="video-writer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while (frame := self._queue.get()) is not None:
            if self._error is None:
                try:
                    self._writer.append_data(frame)
                except Exception as exc:  # reported by put and close
                    self._error = exc

    def put(self, frame: np.ndarray) -> None:
        """Queues a frame (blocks while the queue is full)."""
        self._check()
        self._queue.put(frame)

    def _check(self) -> None:
        if self._error is not None:
            raise VideoError(f"encoding failed: {self._error}")

    def close(self) -> None:
        """Flushes the queue, finishes the file; raises :class:`VideoError` on failure."""
        self._queue.put(None)
        self._thread.join()
        try:
            self._writer.close()
        except Exception as exc:
            self._error = self._error or exc
        self._check()
