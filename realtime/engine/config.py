"""Engine settings: the ``l2d live`` options (:class:`EngineConfig`). Times in seconds of
audio."""

from __future__ import annotations

from dataclasses import dataclass

from learn2dance.realtime.beats.factory import DEFAULT_ACTIVATION
from learn2dance.realtime.choreography.online_decoder import (
    DEFAULT_MODE,
    MAX_LAG_BARS,
    normalise_mode,
)
from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.figure_models import DEFAULT_BEAT_ACCENT, check_beat_accent


@dataclass
class EngineConfig:
    """Engine settings (``l2d live`` options). Times in seconds of audio."""

    mode: str = DEFAULT_MODE  #: best | likely | exchangeable
    lag: int = 0  #: bars of delay of the smoothed label stream
    lookahead: int = 0  #: replay only: bars of evidence after the committed bar
    #: broadcast mode (``--delay-bars L``): each figure is committed having heard its bar
    #: and L - 1 more, and every pose output is delayed by :attr:`delay_s` (0 = off)
    delay_bars: int = 0
    #: broadcast delay in s of audio (None: L bars at the model's tempo x 1.5, plus the
    #: pose delay; see ``Engine.delay_s``)
    delay_s: float | None = None
    #: broadcast mode: when a bar is committed: ``leave`` (default) as its first operation
    #: leaves the delay line (as late as the delay allows: its bar and at least L - 1 more
    #: heard, 1.5 L - 1 at the model's tempo); ``lag``: when bar n begins, the bars <= n - L
    broadcast_commit: str = "leave"
    seed: int = 0
    fps: float = 60.0  #: pose frames per second of audio
    pose_delay_s: float | None = None  #: None = tracker latency + one block
    lost_lock_s: float = 2.0  #: no beat for max(this, 1.25 bars) -> hold bars
    history_s: float = 30.0  #: audio kept for bar features
    control_queue: int = 64
    max_log: int = 100_000  #: cap of the figure / bar logs
    anticipate: str = "structure"
    default_bar_s: float = 2.0  #: hold-bar length before any tempo is known
    #: run the pose generator and the sink calls in their own thread (the "pose thread"):
    #: the audio/block path only queues them. Frames are identical either way (the pose
    #: thread executes the same calls in the same order); False runs them inline.
    pose_thread: bool = False
    #: inline (no pose thread): run the pose generation of a newly decided bar (and the
    #: frames after it) at the start of the next block, not in the block of the decision
    defer_bar_poses: bool = True
    pose_queue: int = 256  #: bound of the pose thread's queue (blocks; full = back-pressure)
    #: centre the beat tracker's tempo prior on the tempo the model was trained at
    #: (``--no-model-tempo`` turns it off: the tracker's default 110 BPM / 0.8 octave)
    model_tempo: bool = True
    #: the live beat tracker: "hybrid" (the classic tracker with the beat network's downbeat
    #: evidence), "network" (the network + bar-pointer tracker), or the classic tracker's
    #: activation "learned", "flux" (hand-made) or a weights .npz
    #: (``--beat-activation``; default ``beats.factory.DEFAULT_ACTIVATION``)
    beat_activation: str = DEFAULT_ACTIVATION
    #: after ``/l2d/resume`` the avatar blends from the held pose into the dance over this
    #: long (s of audio; 0 = snap back at once)
    resume_blend_s: float = 0.3
    #: the bar clock never runs faster than this many times the rate of a bar at the
    #: current tempo: a bar cut short (a downbeat earlier than predicted) ends where its
    #: phase is and the next figure continues from that pose (2.0 until session 6; 1.5
    #: halved the frames with a joint moving > 10 cm, docs/live.md)
    max_phase_rate: float = 1.5
    #: beat-accent time warp of the generated motion (``figure_models.beat_accent``):
    #: 0 = none; the motion runs at (1 - a)x its speed on each beat, (1 + a)x mid-beat
    beat_accent: float = DEFAULT_BEAT_ACCENT
    #: ground the dancer on the floor and lock planted feet (``motion.grounding``, causal,
    #: per frame); ``--no-ground`` leaves the poses as generated
    ground: bool = True

    def __post_init__(self) -> None:
        self.mode = normalise_mode(self.mode)
        self.beat_accent = check_beat_accent(self.beat_accent)
        if not self.max_phase_rate >= 1.0:
            raise ParameterError(f"max_phase_rate must be >= 1, got {self.max_phase_rate}")
        if not self.resume_blend_s >= 0:
            raise ParameterError(f"resume_blend_s must be >= 0 s, got {self.resume_blend_s}")
        if not 0 <= self.lag <= MAX_LAG_BARS:
            raise ParameterError(f"--lag must be 0..{MAX_LAG_BARS} bars, got {self.lag}")
        if self.lookahead < 0:
            raise ParameterError(f"--lookahead must be >= 0 bars, got {self.lookahead}")
        if not 0 <= self.delay_bars <= 16:
            raise ParameterError(f"--delay-bars must be in 0..16 bars, got {self.delay_bars}")
        if self.delay_bars and self.lookahead:
            raise ParameterError("--delay-bars and --lookahead cannot be combined")
        if self.broadcast_commit not in ("leave", "lag"):
            raise ParameterError(
                f"broadcast_commit must be 'leave' or 'lag', got {self.broadcast_commit!r}"
            )
        if self.delay_s is not None and not 0 <= self.delay_s <= 120:
            raise ParameterError(f"delay_s must be in 0..120 s, got {self.delay_s}")
        if not (1.0 <= self.fps <= 480.0):
            raise ParameterError(f"--fps must be in 1..480 frames/s, got {self.fps}")
