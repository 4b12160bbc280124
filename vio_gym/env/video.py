"""Videos of episodes: Gymnasium's ``RecordVideo``, streaming each frame to the encoder.

:class:`StreamingRecordVideo` is :class:`gymnasium.wrappers.RecordVideo` (same triggers,
names, folder and ``fps`` from the environment's ``render_fps``) except for where frames
go: gymnasium keeps every frame of an episode in memory and encodes them at the end
(moviepy); here each frame is piped to ffmpeg as it is captured (imageio-ffmpeg, the
encoder moviepy itself uses, H.264 in MP4), so a minute of 720x540 stereo (~3 MB a frame)
costs no memory, and the file appears whole (written beside, then renamed) when the
recording stops. :func:`record_episode_video` is what ``vio-gym run --video`` uses; it
replaces an existing file only when asked (``overwrite``, ``--overwrite``: a lone file
carries no proof that vio-gym wrote it) and makes a missing parent folder only inside the
current folder (:func:`vio_gym.output_folder.check_parent`).
"""

from __future__ import annotations

import gc
import os
from collections.abc import Callable
from pathlib import Path

import gymnasium
import numpy as np

from vio_gym.errors import VioGymError


class _FrameSink:
    """A list-like target for RecordVideo's frames that encodes them as they arrive."""

    def __init__(self, path: str, fps: float) -> None:
        self.path = path
        self.fps = float(fps)
        self._writer = None
        self._size: tuple[int, int] | None = None
        self._count = 0

    def __len__(self) -> int:
        return self._count

    def append(self, frame: np.ndarray) -> None:
        import imageio_ffmpeg

        frame = np.asarray(frame, dtype=np.uint8)
        if frame.ndim != 3 or frame.shape[2] != 3:
            raise VioGymError(f"render() gave a frame of shape {frame.shape}, expected (H, W, 3)",
                              field="render")
        h, w = frame.shape[:2]
        # yuv420p needs even sizes: pad one black row/column rather than rescale
        even = (w + (w & 1), h + (h & 1))
        if self._writer is None:
            self._size = even
            self._writer = imageio_ffmpeg.write_frames(
                self.path, even, fps=self.fps, codec="libx264", pix_fmt_out="yuv420p",
                macro_block_size=2, quality=5, ffmpeg_log_level="error",
                output_params=["-f", "mp4"],
            )
            self._writer.send(None)  # start ffmpeg
        if even != self._size:
            raise VioGymError(f"frame size changed from {self._size} to {even} during a video",
                              field="render")
        if even != (w, h):
            padded = np.zeros((even[1], even[0], 3), dtype=np.uint8)
            padded[:h, :w] = frame
            frame = padded
        self._writer.send(np.ascontiguousarray(frame))
        self._count += 1

    def __iadd__(self, frames: list[np.ndarray]) -> _FrameSink:
        for f in frames:
            self.append(f)
        return self

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


class StreamingRecordVideo(gymnasium.wrappers.RecordVideo):
    """``gymnasium.wrappers.RecordVideo`` that encodes frames as they come (see the module).

    Takes RecordVideo's arguments; ``disable_logger`` and ``gc_trigger`` keep their
    meaning. A video is ``{video_folder}/{name_prefix}-episode-{i}.mp4`` (or ``-step-``),
    appearing only once complete.

    Example:
        >>> import tempfile, gymnasium, vio_gym
        >>> from vio_gym.env.video import StreamingRecordVideo, count_frames
        >>> folder = tempfile.mkdtemp() + "/videos"
        >>> env = gymnasium.make("vio_gym/SyntheticTunnel-v0", render_mode="rgb_array",
        ...                      sequence_options={"duration": 0.5})
        >>> env = StreamingRecordVideo(env, folder, episode_trigger=lambda i: i == 0)
        >>> obs, _ = env.reset(seed=0)
        >>> done = False
        >>> while not done:
        ...     obs, _, term, trunc, _ = env.step({"pose": [0, 0, 0, 0, 0, 0, 1.0], "status": 1})
        ...     done = term or trunc
        >>> env.close()
        >>> count_frames(f"{folder}/rl-video-episode-0.mp4")  # reset + 11 steps
        12
    """

    def start_recording(self, video_name: str) -> None:
        super().start_recording(video_name)
        final = os.path.join(self.video_folder, f"{video_name}.mp4")
        self.recorded_frames = _FrameSink(f"{final}.part", self.frames_per_sec)
        self._final_path = final

    def stop_recording(self) -> None:
        assert self.recording, "stop_recording was called, but no recording was started"
        sink = self.recorded_frames
        if isinstance(sink, _FrameSink):
            sink.close()
            if len(sink):
                os.replace(sink.path, self._final_path)
            else:
                gymnasium.logger.warn("Ignored saving a video as there were zero frames to save.")
        self.recorded_frames = []
        self.recording = False
        self._video_name = None
        if self.gc_trigger and self.gc_trigger(self.episode_id):
            gc.collect()


def count_frames(path: str | os.PathLike[str]) -> int:
    """Frames in a video file, by decoding it completely with ffmpeg (not from a header)."""
    import imageio_ffmpeg

    n, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
    return int(n)


def _refuse_existing(out: Path) -> None:
    raise VioGymError("exists; vio-gym replaces a file it cannot prove it wrote only with --overwrite",
                      file=str(out), field="--video")


def check_video_path(path: str | os.PathLike[str], *, overwrite: bool = False) -> Path:
    """``path`` if it can receive a video: an ``.mp4`` that does not exist (or ``overwrite``),
    in a folder that exists or may be made (only inside the current folder)."""
    from vio_gym.output_folder import check_parent

    out = Path(path)
    if out.suffix.lower() != ".mp4":
        raise VioGymError(f"the video is written as MP4: name it *.mp4, got {out.name!r}", file=str(out),
                          field="--video")
    if out.is_dir():
        raise VioGymError("is a folder; give the video's file name", file=str(out), field="--video")
    if (out.exists() or out.is_symlink()) and not overwrite:
        _refuse_existing(out)
    check_parent(out, option="--video")
    out.parent.mkdir(parents=True, exist_ok=True)
    return out


def record_episode_video(env: gymnasium.Env, path: str | os.PathLike[str], *,
                         overwrite: bool = False) -> tuple[gymnasium.Env, Callable[[], Path]]:
    """Wrap ``env`` (built with ``render_mode="rgb_array"``) to record its episode to
    ``path`` (an ``.mp4``); returns ``(wrapped env, finish)``. Call ``finish()`` after
    closing the env: it moves the video into place and returns its path. Nothing is
    written at ``path`` unless a recording completed. If several episodes are played (an
    external system's adapter records the stream, then replays its trajectory), the last
    one is kept: the one whose answers were scored. An existing file at ``path`` is
    replaced only with ``overwrite``.
    """
    out = check_video_path(path, overwrite=overwrite)
    if env.render_mode != "rgb_array":
        raise VioGymError("a video needs render_mode='rgb_array'", field="render_mode")
    try:
        import imageio_ffmpeg  # noqa: F401
        import moviepy  # noqa: F401 - gymnasium's RecordVideo insists on it
    except ImportError:
        raise VioGymError("videos need moviepy and imageio-ffmpeg (pip install 'vio-gym[video]')",
                          field="--video") from None
    import tempfile
    import warnings

    folder = Path(tempfile.mkdtemp(prefix=f".{out.name}.recording.", dir=out.parent))  # ours alone

    with warnings.catch_warnings():  # RecordVideo warns about an existing folder: ours is new
        warnings.simplefilter("ignore")
        wrapped = StreamingRecordVideo(env, str(folder), episode_trigger=lambda i: True,
                                       name_prefix="episode", disable_logger=True)

    def finish() -> Path:
        made = max(folder.glob("episode-episode-*.mp4"), default=None,
                   key=lambda p: int(p.stem.rsplit("-", 1)[1]))
        try:
            if made is None:
                raise VioGymError("no video was recorded (the episode produced no frame)", file=str(out),
                                  field="--video")
            if not overwrite and (out.exists() or out.is_symlink()):  # appeared during the episode
                _refuse_existing(out)
            os.replace(made, out)
        finally:
            for leftover in folder.iterdir():
                leftover.unlink()
            folder.rmdir()
        return out

    return wrapped, finish
