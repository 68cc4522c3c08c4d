"""The level controller of StreamFrames: which reduction each interactive frame gets so that a
steering viewer receives frames at its target rate (StreamStart.target_fps).

A level is one rung of a fixed ladder, from the finest (full resolution, full sampling) to the
coarsest the client allows (its floor: `min_width` pixels across, by default a quarter of the
display). Coarser rungs lower the image scale, raise the sample distance (volumes only) and lower
the JPEG quality; each rung costs about 0.6-0.8 of the one above.

The controller is told what each frame cost (`observe`: the seconds from the frame's submission
to its encoded bytes, so queueing, render and encode all count) and answers with the rung of the
next frame (`rung`):

- it keeps a smoothed cost of the rung in use (exponential average) and predicts the other
  rungs' cost from the ladder's relative costs (`Rung.cost`: pixels / sample distance);
- too slow (the smoothed cost above the frame budget): down to the finest rung predicted to fit
  (at least one rung), at once;
- fast enough with headroom (the next finer rung predicted at most `UP_HEADROOM` x the budget,
  after `SETTLE` frames on this rung): up one rung, never more;
- hysteresis: a rung left for being too slow is not tried again for `backoff` frames, and that
  wait doubles each time the same rung fails again (up to `MAX_BACKOFF`), so on steady work
  the level settles instead of alternating between two rungs; the wait is forgotten once a
  rung holds its budget for `MAX_BACKOFF` frames.

The budget is `BUDGET_SHARE / target_fps`: the rest of a frame's period is the transport's and
the client's. A plain class with no clock of its own: tests drive it with made-up costs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

# The share of a frame period the server's own work (queue + render + encode) may take.
BUDGET_SHARE = 0.85
UP_HEADROOM = 0.75   # go up only when the finer rung is predicted this far under the budget
DOWN_MARGIN = 0.9    # when going down, aim this far under the budget
SMOOTHING = 0.35     # weight of the newest cost in the running average
FIRST_WEIGHT = 0.7   # ... for the first frame on a rung (the average held only a prediction)
SETTLE = 3           # frames on a rung before it may go up
FIRST_BACKOFF = 32   # frames before a rung that was too slow is tried again ...
MAX_BACKOFF = 1024   # ... doubling each time it fails again, up to this


@dataclass(frozen=True)
class Rung:
    """One level of reduction: frame = display x scale, sample distance x sd_scale, JPEG quality."""

    scale: float
    sd_scale: float
    quality: int

    @property
    def cost(self) -> float:
        """The relative cost of a frame at this rung (1 = full resolution, full sampling)."""
        return self.scale * self.scale / self.sd_scale


# (image scale, sample distance scale), finest first: the sample distance goes first (a longer
# step is hardly visible with opacity correction), then the resolution in steps of 2^(-1/4).
_STEPS = ((1.0, 1.0), (1.0, 1.5), (1.0, 2.0), (0.84, 2.0), (0.71, 2.0), (0.71, 3.0), (0.59, 3.0), (0.5, 3.0),
          (0.5, 4.0), (0.42, 4.0), (0.35, 4.0), (0.35, 6.0), (0.3, 6.0), (0.25, 6.0), (0.25, 8.0), (0.21, 8.0),
          (0.18, 8.0), (0.15, 8.0), (0.125, 8.0))


def ladder(width: int, min_width: int, quality: int, coarse_quality: int, sampled: bool = True) -> list[Rung]:
    """The rungs for a display `width` pixels wide, finest first, none narrower than `min_width`
    (the floor; the coarsest rung is exactly the floor). quality: JPEG quality of the finest rung,
    falling linearly to coarse_quality at the coarsest. sampled=False (a mesh): image scale only."""
    if width < 1 or min_width < 1:
        raise ValueError(f"display width {width} and floor min_width {min_width} must be >= 1")
    floor = min(1.0, min_width / width)
    seen: dict[tuple[float, float], None] = {}
    for s, d in _STEPS:
        key = (max(s, floor), d if sampled else 1.0)
        seen.setdefault(key)
    pairs = list(seen)
    n = len(pairs)
    rungs = []
    for i, (s, d) in enumerate(pairs):
        q = round(quality + (coarse_quality - quality) * (i / (n - 1) if n > 1 else 1.0))
        rungs.append(Rung(s, d, max(1, min(100, q))))
    return rungs


class FrameRateController:
    """Picks the rung of each interactive frame from the measured cost of the frames before.

    target_fps > 0; rungs: finest first (see `ladder`); start: the rung of the first frame."""

    def __init__(self, target_fps: float, rungs: list[Rung], start: int = 0):
        if not (math.isfinite(target_fps) and target_fps > 0):
            raise ValueError(f"target_fps = {target_fps} must be a finite number > 0")
        if not rungs:
            raise ValueError("the ladder has no rungs")
        self.target_fps = float(target_fps)
        self.budget_s = BUDGET_SHARE / self.target_fps
        self.rungs = rungs
        self.current = min(max(0, int(start)), len(rungs) - 1)
        self.cost_s: float | None = None   # smoothed cost of the current rung
        self._frames_on_rung = 0
        self._blocked_until: dict[int, int] = {}  # rung -> frame count before which it is not tried
        self._backoff: dict[int, int] = {}        # rung -> the next wait after it fails again
        self._frames = 0
        self._held_since = 0                      # frame count when the current rung last met the budget

    @property
    def rung(self) -> int:
        """The rung of the next frame."""
        return self.current

    @property
    def level(self) -> Rung:
        return self.rungs[self.current]

    def predict(self, rung: int) -> float:
        """Predicted seconds of a frame at `rung` (from the smoothed cost of the current rung)."""
        if self.cost_s is None:
            return 0.0
        return self.cost_s * self.rungs[rung].cost / self.rungs[self.current].cost

    def observe(self, rung: int, cost_s: float) -> int:
        """A frame rendered at `rung` cost `cost_s` seconds; returns the rung of the next frame.
        A frame of another rung than the current one (it was queued before a change) is ignored."""
        if not math.isfinite(cost_s) or cost_s < 0:
            raise ValueError(f"cost_s = {cost_s} must be a finite number >= 0")
        self._frames += 1
        if rung != self.current:
            return self.current
        w = FIRST_WEIGHT if self._frames_on_rung == 0 else SMOOTHING  # a new rung: trust its frame more
        self.cost_s = cost_s if self.cost_s is None else (1 - w) * self.cost_s + w * cost_s
        self._frames_on_rung += 1
        if self.cost_s > self.budget_s and self.current < len(self.rungs) - 1:
            self._down()
        elif self.cost_s <= self.budget_s:
            if self._frames - self._held_since >= MAX_BACKOFF:  # steady for long: forget old failures
                self._backoff.clear()
                self._held_since = self._frames
            up = self.current - 1
            if (up >= 0 and self._frames_on_rung >= SETTLE and self._blocked_until.get(up, 0) <= self._frames
                    and self.predict(up) <= UP_HEADROOM * self.budget_s):
                self._move(up)
        return self.current

    def _down(self) -> None:
        bad = self.current
        wait = self._backoff.get(bad, FIRST_BACKOFF)
        self._blocked_until[bad] = self._frames + wait
        self._backoff[bad] = min(2 * wait, MAX_BACKOFF)
        target = bad + 1
        while target < len(self.rungs) - 1 and self.predict(target) > DOWN_MARGIN * self.budget_s:
            target += 1
        self._move(target)

    def _move(self, rung: int) -> None:
        self.cost_s = self.predict(rung)
        self.current = rung
        self._frames_on_rung = 0
        self._held_since = self._frames


def start_rung(rungs: list[Rung], scale: float, sd_scale: float) -> int:
    """The rung whose cost is nearest (in ratio) to a frame at `scale` and `sd_scale`."""
    want = scale * scale / sd_scale
    return min(range(len(rungs)), key=lambda i: abs(math.log(rungs[i].cost / want)))
