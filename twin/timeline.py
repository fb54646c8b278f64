"""What each video frame shows: a pose of the run, its step, and whether a card is drawn.

Robot runs are shown at ``speed`` simulated seconds per video second (the nearest trajectory
frame), optionally pausing ``hold`` seconds after each step. A physics run records only each
object's settling (a fraction of a second), so every step gets a slot of ``hold`` seconds
(1 s by default): the object comes down from above the rim to its planned pose (the first
:data:`DESCENT_FRACTION` of the slot, slowing as it arrives), settles in real time as it did
in the simulation, and the settled scene stays on screen for the rest. A title card
(:data:`TITLE_SECONDS`) opens the video and an end card with the metrics (:data:`END_SECONDS`)
closes it. The same run and options give the same frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.physics import PARKING_Z
from twin.replay import frame_indices
from twin.runlog import RunData
from twin.video import VideoOptions

TITLE_SECONDS = 2.0  # [s] of video
END_SECONDS = 3.0  # [s] of video
PHYSICS_HOLD = 1.0  # [s] of video per physics step when --hold is not given
DESCENT_FRACTION = 0.4  # part of a physics step's slot the object takes to come down
DESCENT_LIFT = 0.12  # [m] at least this far above its planned pose the descent starts
RIM_CLEARANCE = 0.04  # [m] and with its bottom at least this far above the rim
SETTLE_SPEED = 1.0  # simulated seconds per video second while an object settles
NO_CARD, TITLE, END = 0, 1, 2


@dataclass(frozen=True)
class Timeline:
    """The frames of a video.

    Attributes:
        rows: distinct poses ``[R, nq]`` shown.
        row: pose of each frame ``[F]`` (an index into ``rows``).
        step: step of each frame ``[F]``, whose caption it shows (``len(run.steps)``: the
            final caption; ``-1`` on the title card).
        card: ``[F]``: :data:`NO_CARD`, :data:`TITLE` or :data:`END`.
        rest: ``bool[F]``: the step's object has come to rest (a physics step's settled
            scene, a robot step's ``hold`` pause): the caption counts it as packed
            (:func:`twin.replay.rest_captions`).
    """

    rows: np.ndarray
    row: np.ndarray
    step: np.ndarray
    card: np.ndarray
    rest: np.ndarray

    def __len__(self) -> int:
        return len(self.row)


class _Builder:
    """Collects frames; a pose appended twice in a row is stored once."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.row: list[int] = []
        self.step: list[int] = []
        self.card: list[int] = []
        self.rest: list[bool] = []

    def add(self, qpos: np.ndarray, step: int, count: int = 1, card: int = NO_CARD,
            rest: bool = False) -> None:
        if not self.rows or not np.array_equal(self.rows[-1], qpos):
            self.rows.append(np.array(qpos, dtype=float, copy=True))
        self.row += [len(self.rows) - 1] * count
        self.step += [step] * count
        self.card += [card] * count
        self.rest += [rest] * count

    def build(self) -> Timeline:
        return Timeline(rows=np.array(self.rows), row=np.array(self.row, dtype=int),
                        step=np.array(self.step, dtype=int),
                        card=np.array(self.card, dtype=np.int8),
                        rest=np.array(self.rest, dtype=bool))


def _frames(seconds: float, fps: float) -> int:
    return max(1, round(seconds * fps))


def robot_timeline(times: np.ndarray, qpos: np.ndarray, steps: np.ndarray,
                   options: VideoOptions) -> list[tuple[int, int, bool]]:
    """(trajectory frame, step, pause) of each frame of a robot run's motion, pausing
    ``options.hold`` seconds (if given) after each step."""
    frames = []
    indices = frame_indices(times, options.fps, options.speed)
    pause = 0 if not options.hold else _frames(options.hold, options.fps)
    for n, index in enumerate(indices):
        frames.append((int(index), int(steps[index]), False))
        ends = n == len(indices) - 1 or steps[indices[n + 1]] != steps[index]
        if pause and ends:
            frames += [(int(index), int(steps[index]), True)] * pause
    return frames


def _body_address(run: RunData, step: dict) -> int | None:
    body = (step.get("execution") or {}).get("body")
    record = (run.run.get("bodies") or {}).get(body)
    return None if record is None else int(record["qposadr"])


def physics_timeline(run: RunData, times: np.ndarray, qpos: np.ndarray, steps: np.ndarray,
                     options: VideoOptions, rim_z: float, out: _Builder) -> None:
    """Appends the frames of a physics run's steps to ``out`` (see the module docstring).

    Args:
        run: the run.
        times: trajectory times ``[T]`` [s].
        qpos: trajectory poses ``[T, nq]``.
        steps: the step of each trajectory frame ``[T]``.
        options: fps and hold.
        rim_z: world height of the container rim [m].
        out: the frames so far.
    """
    fps = options.fps
    slot = PHYSICS_HOLD if options.hold is None else options.hold
    shown = qpos[0]
    for k, record in enumerate(run.steps):
        chunk = np.flatnonzero(steps == k)
        if len(chunk) == 0:
            out.add(shown, k, _frames(slot / 2, fps))  # nothing executed: a short pause
            continue
        first = qpos[chunk[0]]
        descent = _frames(slot * DESCENT_FRACTION, fps)
        adr = _body_address(run, record)
        if adr is not None:
            lift = max(DESCENT_LIFT, rim_z + RIM_CLEARANCE - float(first[adr + 2]))
            for j in range(descent):
                pose = np.array(first, copy=True)
                pose[adr + 2] += lift * (1.0 - j / descent) ** 2  # slows as it arrives
                out.add(pose, k)
        settle = chunk[frame_indices(times[chunk], fps, SETTLE_SPEED)]
        for index in settle:
            out.add(qpos[index], k)
        rest = slot - (descent if adr is not None else 0) / fps - len(settle) / fps
        shown = qpos[chunk[-1]]
        out.add(shown, k, _frames(max(rest, 0.0), fps), rest=True)


def _title_pose(run: RunData, qpos: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """The first pose with the first step's object parked (physics runs spawn it at once)."""
    pose = np.array(qpos[0], copy=True)
    first = int(steps[0]) if len(steps) else 0
    if run.run.get("mode") == "physics" and first < len(run.steps):
        adr = _body_address(run, run.steps[first])
        if adr is not None:
            pose[adr + 2] = PARKING_Z
    return pose


def video_timeline(run: RunData, times: np.ndarray, qpos: np.ndarray, steps: np.ndarray,
                   options: VideoOptions, rim_z: float) -> Timeline:
    """Every frame of the video of ``run`` (see the module docstring).

    Args:
        run: a physics or robot run.
        times: trajectory times ``[T]`` [s].
        qpos: trajectory poses ``[T, nq]``.
        steps: the step of each trajectory frame ``[T]`` (:func:`twin.replay.step_captions`).
        options: fps, speed, hold and cards.
        rim_z: world height of the container rim [m] (physics descents start above it).
    """
    out = _Builder()
    final = len(run.steps)
    if options.cards:
        out.add(_title_pose(run, qpos, steps), -1, _frames(TITLE_SECONDS, options.fps), TITLE)
    if run.run.get("mode") == "physics":
        physics_timeline(run, times, qpos, steps, options, rim_z, out)
    else:
        for index, step, pause in robot_timeline(times, qpos, steps, options):
            out.add(qpos[index], step, rest=pause)
    if options.cards:
        out.add(qpos[-1], final, _frames(END_SECONDS, options.fps), END)
    elif out.step:
        out.step[-1] = final  # the last frame shows the final caption
    else:
        out.add(qpos[-1], final)
    return out.build()
