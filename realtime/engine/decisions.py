"""Which figure each bar dances (:class:`FigureDecisions`): at each bar end the bar's
CSCC is scored by the measure models and observed by the online decoder, and the next
bar's figure is committed (live), or the analysed bars are observed up to the look-ahead
(replay, :mod:`.lookahead`).

**Broadcast mode** (``delay_bars = L >= 1``, ``l2d live --delay-bars L``): a bar begins
with its figure pending. The pose path holds every operation back in the
:mod:`.delay_line`, which fills in the committed figure (:meth:`FigureDecisions.resolve`).
A bar is committed as its first operation leaves the line (``broadcast_commit =
"leave"``, the default): as late as the delay allows, having heard its bar and the bars
after it up to then (at least ``L - 1``; ``1.5 L - 1`` at the model's tempo). With
``"lag"``, when bar ``n`` begins the bars up to ``n - L`` are committed, each having been
heard with exactly the ``L - 1`` bars after it. Either way the decoder's lattice rules
with look-ahead decide: the fixed-lag decoding of the paper's Viterbi. A commit that has
heard fewer than ``L - 1`` bars after its own (a bar longer than the delay allows) is
counted (``late_commits``); at a lost beat lock and at the end every heard bar is
committed."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from learn2dance.realtime.choreography.cscc import bar_cscc, context_samples
from learn2dance.realtime.choreography.model import DanceModel
from learn2dance.realtime.choreography.online_decoder import OnlineDecoder
from learn2dance.realtime.engine.audio_history import AudioHistory
from learn2dance.realtime.engine.bar_clock import Bar
from learn2dance.realtime.engine.config import EngineConfig
from learn2dance.realtime.engine.lookahead import FileAnalysis
from learn2dance.realtime.engine.ops import PENDING_LABEL, BarOp, BeginBarOp, FrameOp, PoseOp
from learn2dance.realtime.engine.stats import EngineStats
from learn2dance.realtime.engine.streaming_features import (
    StreamingBarScorer,
    bar_descriptor,
    streams,
    warm_up,
)


class FigureDecisions:
    """The decoding half of the engine: bar emissions in, a committed figure per bar out.

    decoder : the :class:`OnlineDecoder` over the model's decoding states; streaming :
    the per-block scorer (None when the model's scorer cannot stream: scored at the bar
    end); analysis : the whole-file analysis in look-ahead replay (else None); forced :
    the decoding state ``/l2d/figure`` asked for (next commit); next_bar : the next decoder
    bar index; restart_pending : restart the decoder at the next decoded bar (beats came
    back); commit_meter : the meter of the bar last committed; observed : look-ahead bars
    observed; precommitted : look-ahead: the next bar, committed early."""

    def __init__(
        self,
        model: DanceModel,
        config: EngineConfig,
        tracker: Any,
        stats: EngineStats,
        history: AudioHistory,
    ) -> None:
        self.model = model
        self.states = model.decoding_states()
        self.labels = list(self.states.labels)
        #: label -> decoding state (an n-gram's label: its last state)
        self.label_index = {lab: i for i, lab in enumerate(self.labels)}
        self.cfg = config
        self.tracker = tracker
        self.st = stats
        self.history = history
        self.sr = model.sample_rate
        self.decoder = OnlineDecoder(
            self.states.log_trans,
            self.states.log_start,
            mode=config.mode,
            lag=config.lag,
            seed=config.seed,
            groups=self.states.groups,
            anticipate=config.anticipate,
            state_label=self.states.state_label,
        )
        self.context = context_samples(model.features)
        self.streaming: StreamingBarScorer | None = None
        if streams(model.scorer):
            self.streaming = StreamingBarScorer(model.scorer, model.features)
        self.analysis: FileAnalysis | None = None
        self.forced: int | None = None
        self.next_bar = 0
        self.restart_pending = False
        self.commit_meter: int | None = None
        self.observed = 0
        self.precommitted: tuple[int, Any] | None = None
        #: broadcast mode: bars of delay (0 = commit each bar as it starts)
        self.delay_bars = int(config.delay_bars)
        self.heard_bar = 0  #: broadcast: the decoder bar the next heard bar gets
        #: broadcast: decoder bar -> (show bar, start, end) of the heard bars not committed
        self.heard: dict[int, tuple[int, float, float, str, float]] = {}
        self.committed_labels: dict[int, str] = {}  #: broadcast: decoder bar -> figure
        self.late_commits = 0
        self.regrid_bars = 0  #: broadcast: past bars re-gridded on the locked grid
        self.regrid_dropped = 0  #: broadcast: heard bars those re-grids replaced

    # ------------------------------------------------------------------ audio
    def push_audio(self, flush: bool = False) -> None:
        """Live: compute the bar features the audio written so far completes (``flush``:
        all of them now, not in a batch later: a bar ends in the next block)."""
        if self.streaming is not None and self.analysis is None:
            self.streaming.push(self.history.segment, self.history.written, flush)

    def begin_bar(self, start: float) -> None:
        """Live: a bar starts (or its start was re-dated) at ``start`` s."""
        if self.streaming is not None and self.analysis is None:
            self.streaming.begin_bar(start)

    def warm_up(self) -> None:
        """Run the bar-end code once before the show (live, streaming scorer only)."""
        if self.streaming is not None and self.analysis is None:
            warm_up(self.model.scorer, self.model.features, self.sr)

    # ------------------------------------------------------------------ observing
    def observe_live(self, bar: Bar) -> None:
        """Score the bar that just ended and let the decoder observe it."""
        s = bar.confirmed_start if bar.confirmed_start is not None else bar.start
        e = bar.end
        if e - s < 0.25:
            e = s + 0.25
        if self.streaming is not None:
            lb, desc = self._streamed_emissions(bar, e)
        else:
            lb, desc = self._bar_end_emissions(bar, s, e)
        self.decoder.observe(bar.decoder_bar, lb, desc)
        for sm in self.decoder.published:
            self.st.log_smoothed(sm, self.cfg.max_log)
        if self.delay_bars:  # logged when committed
            self.heard[bar.decoder_bar] = (bar.index, s, e, bar.clock, bar.clock_tempo_bpm)
        else:
            self.st.log_bar(
                bar.index, s, e, bar.label, self.cfg.max_log, bar.clock, bar.clock_tempo_bpm
            )

    def _streamed_emissions(self, bar: Bar, e: float) -> tuple[np.ndarray, Any]:
        r = self.streaming.end_bar(e, self.history.segment, self.history.written)
        if r is None:
            return np.zeros(len(self.labels)), None
        lb, desc = r[0], bar_descriptor(r[1])
        if self.states.state_label is not None:
            lb = lb[self.states.state_label]
        return self._meter_penalised(lb, bar), desc

    def _bar_end_emissions(self, bar: Bar, s: float, e: float) -> tuple[np.ndarray, Any]:
        a = int(s * self.sr) - self.context
        b = int(e * self.sr) + self.context
        seg, a0 = self.history.segment(a, b)
        if seg.size < int(0.2 * self.sr):
            return np.zeros(len(self.labels)), None
        F = bar_cscc(
            seg,
            self.sr,
            self.model.features,
            segment_start_s=a0 / self.sr,
            bar_start_s=s,
            bar_end_s=e,
        )
        lb = self._meter_penalised(np.asarray(self.states.score(F), float), bar)
        return lb, bar_descriptor(F)

    def _meter_penalised(self, lb: np.ndarray, bar: Bar) -> np.ndarray:
        """Multi-meter models: a bar's emissions favour the units of the bar's meter."""
        pen = self.states.meter_penalty(bar.meter)
        return lb if pen is None else lb + pen

    def observe_upto(self, limit: int) -> None:
        """Look-ahead replay: observe the analysed bars ``< limit``."""
        a = self.analysis
        while self.observed < limit:
            k = self.observed
            self.decoder.observe(k, a.log_b[k], a.descriptors[k])
            for sm in self.decoder.published:
                self.st.log_smoothed(sm, self.cfg.max_log)
            self.observed += 1

    # ------------------------------------------------------------------ committing
    def restart_if_pending(self) -> None:
        """Beats are back: the decoder restarts from its start distribution."""
        if self.restart_pending:
            self.decoder.restart(self.heard_bar if self.delay_bars else self.next_bar)
            self.restart_pending = False
            if self.st.bars > 0:
                self.st.relocks += 1
                self.st.log(f"beat lock regained: decoding again from bar {self.next_bar}")

    def commit(self) -> tuple[int, Any]:
        """Commit the next decoder bar: ``(state, commit)``."""
        force, self.forced = self.forced, None
        if force is not None:
            force = self._resolve_force(force)
        meter = self.current_meter()
        # a heard bar's emissions carry its meter already (look-ahead replay, broadcast)
        heard = (self.analysis is not None and self.cfg.lookahead > 0) or self.delay_bars > 0
        mask = None if heard else self.states.meter_mask(meter)
        self.commit_meter = meter
        c = self.decoder.commit(self.next_bar, force=force, meter_mask=mask)
        if force is not None and self.decoder.last_refusal:
            self.st.control_refused += 1
            self.st.log(
                f"/l2d/figure {self.labels[force]} refused at bar {self.next_bar}: "
                f"{self.decoder.last_refusal}"
            )
        self.next_bar += 1
        return c.state, c

    # ------------------------------------------------------------------ broadcast
    def begin_heard(self) -> int:
        """Broadcast: a decoded bar begins with its figure pending; returns its decoder
        bar, after committing the bars it completes the delay of (``<= bar - L``)."""
        d = self.heard_bar
        self.heard_bar += 1
        if self.cfg.broadcast_commit == "lag":
            self.commit_through(d - self.delay_bars)
        return d

    def commit_through(self, d: int, count_late: bool = True) -> None:
        """Broadcast: commit every heard bar up to decoder bar ``d`` (in order); a commit
        that has heard fewer than L - 1 bars after its bar is counted late (not at a lost
        lock, the end or a re-grid: ``count_late`` False)."""
        while self.next_bar <= d and self.next_bar < self.heard_bar:
            seen = self.decoder.K - self.next_bar
            state, c = self.commit()
            label = self.labels[state]
            self.committed_labels[c.bar] = label
            self.late_commits += int(count_late and seen < self.delay_bars - 1)
            nan = float("nan")
            show, s, e, clock, bpm = self.heard.pop(c.bar, (-1, nan, nan, "audio", 0.0))
            self.st.log_figure((show, round(s, 4), state, c.how), self.cfg.max_log)
            if show >= 0:
                self.st.log_bar(show, s, e, label, self.cfg.max_log, clock, bpm)
        for b in [b for b in self.committed_labels if b < d - 4 * self.decoder.history_bars]:
            del self.committed_labels[b]

    def commit_heard(self) -> None:
        """Broadcast: commit every bar heard so far (lost lock, end of the show)."""
        if self.delay_bars:
            self.commit_through(self.heard_bar - 1, count_late=False)

    def regrid(self, bars: list[Bar]) -> None:
        """Broadcast mode, hindsight re-grid (:mod:`.regrid`): the heard bars not yet
        committed are dropped and ``bars`` (past bars on the locked grid, in order, whose
        ``decoder_bar`` is set here) are observed instead, on a new lattice; they are
        committed as usual, ``delay_bars`` bars later."""
        self.regrid_dropped += len(self.heard)
        self.heard.clear()
        d = self.heard_bar
        self.decoder.restart(d)
        self.next_bar = d
        for bar in bars:
            bar.decoder_bar = d
            r = None if self.streaming is None else self.streaming.score_span(bar.start, bar.end)
            if r is None:
                lb, desc = self._bar_end_emissions(bar, bar.start, bar.end)
            else:
                lb, desc = r[0], bar_descriptor(r[1])
                if self.states.state_label is not None:
                    lb = lb[self.states.state_label]
                lb = self._meter_penalised(lb, bar)
            self.decoder.observe(d, lb, desc)
            self.heard[d] = (bar.index, bar.start, bar.end, bar.clock, bar.clock_tempo_bpm)
            d += 1
        self.heard_bar = d
        self.regrid_bars += len(bars)

    def label_of(self, d: int) -> str:
        """Broadcast: the figure committed for decoder bar ``d`` (committed now, on the
        evidence so far, if it is not yet: ``broadcast_commit = "leave"``, or a bar
        longer than the delay allows)."""
        if d not in self.committed_labels and d >= self.next_bar:
            self.commit_through(d)
        return self.committed_labels.get(d, "")

    def resolve(self, op: PoseOp) -> PoseOp:
        """Broadcast: ``op`` with its pending figure filled in (the :mod:`.delay_line`
        calls it as the operation leaves)."""
        if isinstance(op, (FrameOp, BeginBarOp)) and op.label == PENDING_LABEL:
            return replace(op, label=self.label_of(op.decoder_bar))
        if isinstance(op, BarOp) and op.info.label == PENDING_LABEL:
            d = int(op.info.extra.get("decoder_bar", -1))
            label = self.label_of(d)
            nxt = self.committed_labels.get(d + 1)
            extra = dict(op.info.extra, next_is_prediction=nxt is None)
            nxt = nxt if nxt is not None else self._likely_successor(d, label)
            return BarOp(replace(op.info, label=label, next_label=nxt, extra=extra))
        return op

    def _likely_successor(self, d: int, label: str) -> str:
        if label not in self.label_index:
            return ""
        row = self.states.log_trans[self.decoder.committed.get(d, self.label_index[label])]
        return self.labels[int(np.argmax(row))] if np.isfinite(row).any() else ""

    def precommit(self, t: int) -> str | None:
        """Look-ahead replay: observe the bars bar ``t`` may see (``< t + lookahead``)
        and commit it; kept in :attr:`precommitted` until bar ``t`` starts. None after
        the last bar."""
        T = self.analysis.log_b.shape[0]
        if t >= T:
            return None
        self.observe_upto(min(T, t + self.cfg.lookahead))
        self.precommitted = self.commit()
        return self.labels[self.precommitted[0]]

    def _resolve_force(self, force: int) -> int:
        """n-gram models: ``/l2d/figure X`` names a label; several decoding states emit it
        (one per history). Pick the one the committed history can reach (else the first:
        the decoder then refuses it and says why)."""
        if self.states.state_label is None:
            return force
        lab = self.labels[force]
        cand = [i for i, x in enumerate(self.labels) if x == lab]
        prev = self.decoder.committed.get(self.next_bar - 1)
        ok = np.isfinite(self.states.log_start) if prev is None else self.decoder.allowed[prev]
        return next((i for i in cand if ok[i]), cand[0])

    def current_meter(self) -> int | None:
        """Multi-meter models: the meter of the bar being committed (the offline analysis's
        in replay, else the tracker's current estimate); None otherwise."""
        if not self.model.multi_meter:
            return None
        if self.analysis is not None:
            return int(self.analysis.meter)
        return int(getattr(self.tracker, "meter", self.model.meter) or self.model.meter)

    def predicted_next(self, bar: Bar) -> str:
        """Live: the transition model's most likely allowed successor of ``bar``'s figure
        ("" for a hold bar or when none)."""
        if bar.hold or bar.label not in self.label_index:
            return ""
        # the decoding state committed for this bar (an n-gram history, or the label)
        state = self.decoder.committed.get(bar.decoder_bar, self.label_index[bar.label])
        row = self.states.log_trans[state]
        if np.isfinite(row).any():
            return self.labels[int(np.argmax(row))]
        return ""
