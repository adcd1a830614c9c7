"""The bar clock: the current bar, its phase, and how the beats move it.

**Bar clock (phase lock).** The current bar has a start ``S`` and an expected end ``E``
(the tracker's prediction of the next downbeat, refreshed at every beat). The bar phase
advances each frame by ``(1 - phase) * dt / (E - t)``: it reaches 1 exactly at ``E``, never
jumps and never runs backwards, so a figure's motion spans exactly its bar even when the
tempo drifts (a drift only changes how fast the remaining phase is covered). The rate is
capped at ``max_phase_rate`` (1.5) times the rate of a bar at the current tempo (or of its planned length, if
shorter): a bar cut far short (the hold bar when beats return, a downbeat much earlier
than predicted) ends at the phase it reached and the next bar continues from that pose,
instead of playing the rest of the figure in a frame. Within the bar the clock is also
*beat-locked*: a reported beat at ``t`` that is beat k of the bar (by its time in the bar)
makes the clock aim at phase ``k / meter`` at ``t`` and ``(k + 1) / meter`` at the
tracker's predicted next beat, the same rule, with the beat points as targets before the
bar end. So the figure's beats (and the beat accent of the generated motion,
``--beat-accent``) fall on the music beats, as the offline synthesis warps the bar phase
onto the beats. A downbeat that arrives early ends the bar at the next frame; one within half a beat of ``S`` re-dates ``S`` (used for
the bar's features). At the bar end the bar's CSCC is computed over ``[S, E)`` with
:func:`~learn2dance.realtime.choreography.cscc.bar_cscc` (context samples on both sides, as in
training), scored, observed by the decoder, and the next bar's figure is committed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class Bar:
    """One bar of the show (a decoded bar or a hold bar)."""

    index: int  #: show bar number (hold bars included)
    decoder_bar: int  #: the decoder's bar index, -1 for a hold bar
    start: float  #: s of audio
    end: float  #: expected end (s)
    label: str
    confirmed_start: float | None = None  #: a downbeat within half a beat of ``start``
    hold: bool = False
    meter: int | None = None  #: the bar's meter when committed (multi-meter models)
    clock: str = "audio"  #: the clock of the bar's last beat: audio (tracker), link, midi
    clock_tempo_bpm: float = 0.0  #: that beat's tempo
    planned: float = field(init=False)  #: duration planned at the bar's start (s)

    def __post_init__(self) -> None:
        self.planned = max(self.end - self.start, 1e-3)


class BarClock:
    """The current bar and its phase, moved by audio time and by the tracked beats.

    bar : the current :class:`Bar` (None before the first); phase : its phase in [0, 1);
    t : audio time the phase was last moved to (s); aims : beat-lock points
    ``(bar index, audio time, phase)`` the phase must pass; nominal_bar_s : the length of
    a bar at the current tempo; predicted_end : the tracker's predicted end of the bar
    after the one a downbeat just ended (None: one nominal bar); tempo_bpm, last_beat_s :
    the last beat's tempo and time."""

    def __init__(self, default_bar_s: float, max_phase_rate: float) -> None:
        self.max_phase_rate = max_phase_rate
        self.bar: Bar | None = None
        self.phase = 0.0
        self.t = 0.0
        self.aims: list[tuple[int, float, float]] = []
        self.nominal_bar_s = default_bar_s
        self.predicted_end: float | None = None
        self.tempo_bpm = 0.0
        self.last_beat_s = -math.inf

    def begin(self, bar: Bar) -> None:
        """Start ``bar`` at phase 0."""
        self.bar = bar
        self.phase = 0.0
        self.t = bar.start

    def locked_at(self, t: float, lost_lock_s: float) -> bool:
        """A beat was reported within ``max(lost_lock_s, 1.25 bars)`` before ``t``."""
        return (t - self.last_beat_s) < max(lost_lock_s, 1.25 * self.nominal_bar_s)

    def on_beat(self, t: float, position: int, next_downbeat: float | None, meter: int) -> bool:
        """A beat at ``t``, ``position`` in its bar (1 = downbeat): move the current bar's
        expected end. True when the beat re-dated the bar's start (a downbeat within half
        a beat of it)."""
        bar = self.bar
        cur = self.t
        if bar is None:
            return False
        if bar.hold:
            if position == 1:
                # beats are back: the next bar starts at this downbeat (or now)
                bar.end = max(t, cur + 1e-6)
                self.predicted_end = float(next_downbeat) if next_downbeat is not None else None
            return False
        nd = next_downbeat
        dur = max(bar.end - bar.start, 1e-3)
        redated = False
        if position == 1:
            if abs(t - bar.start) < 0.5 * dur / meter:  # within half a beat: re-date S
                bar.confirmed_start = t
                redated = True
                if nd is not None and nd > cur:
                    bar.end = float(nd)
            else:
                # the downbeat ends the current bar (early, on time, or a phase jump)
                bar.end = max(t, cur + 1e-6)
                self.predicted_end = float(nd) if nd is not None else None
        elif nd is not None and nd > cur and abs(nd - bar.end) < 0.5 * dur:
            bar.end = float(nd)
        return redated

    def aim_beats(self, t: float, next_t: float | None, meter: int) -> None:
        """Beat-lock the bar phase: the beat at ``t`` is beat k of the current bar (k by
        its time within the bar), so the phase should be ``k / meter`` at ``t`` and
        ``(k + 1) / meter`` at the predicted next beat: the clock aims at those points
        (:meth:`advance`) instead of running linearly to the bar end, as the offline
        synthesis warps the bar phase onto the beats (``bar_phase_knots``)."""
        bar = self.bar
        if bar is None or bar.hold or meter < 2:
            return
        dur = bar.end - bar.start
        if not dur > 0:
            return
        k = round(meter * (t - bar.start) / dur)
        aims = []
        if 1 <= k <= meter - 1:
            aims.append((bar.index, t, k / meter))
        if next_t is not None and next_t > t:
            if 0 <= k <= meter - 2:
                aims.append((bar.index, float(next_t), (k + 1) / meter))
            elif k == meter:
                # the downbeat that ends this bar (reported before the frames reach it):
                # the next beat is the second beat of the next bar
                aims.append((bar.index + 1, float(next_t), 1.0 / meter))
        self.aims = aims

    def advance(self, t: float) -> None:
        """Move the phase of the current bar to audio time ``t`` (``t`` before its end:
        the engine rolls bars over first)."""
        bar = self.bar
        dt = t - self.t
        t_aim, ph_aim = bar.end, 1.0
        for b_i, ta, pa in self.aims:  # the next beat point of this bar still ahead
            if b_i == bar.index and self.t + 1e-9 < ta < bar.end and pa > self.phase:
                t_aim, ph_aim = ta, pa
                break
        rem = t_aim - self.t
        if dt > 0:
            step = (ph_aim - self.phase) * min(1.0, dt / max(rem, dt))
            # never faster than max_phase_rate (1.5) x the rate of a bar at the current
            # tempo (or of the bar's planned length, if shorter: replay bars are exact): a
            # bar cut short (beats return during a hold bar, a downbeat far earlier than
            # predicted) ends where its phase is and the next bar continues from that
            # pose, instead of rushing the rest of the figure (a whole bar of travel)
            bar_s = self.nominal_bar_s
            nominal = min(bar_s, bar.planned) if bar_s > 0 else bar.planned
            self.phase += min(step, self.max_phase_rate * dt / nominal)
        self.phase = min(self.phase, 1.0 - 1e-9)
        self.t = t
