"""Stuck detection for AUTO: commanded motion the robot does not make, or no progress.

Two rules, each enough on its own (docs/perception-control.md, "Stuck"):

* **Stalled** — over the last ``stall_window_s`` the commands asked for at least 6 cm of travel
  or 0.5 rad of turning, and odometry shows less than a quarter of it: the robot is pushing
  against something, or its wheels slip.
* **No progress** — for ``stuck_after_s`` the goal came no nearer by ``PROGRESS_M`` and the
  robot got no farther than ``WANDER_M`` from where it last made progress: it turns in a
  corner, or shuttles back and forth, without getting anywhere.  Wandering farther buys time
  for a detour, but twice ``stuck_after_s`` without the goal coming nearer is stuck anyway
  (a gap too narrow to pass: the robot would search along the wall for ever).

The watch only looks; the arbiter turns a finding into the STUCK mode.
"""
from __future__ import annotations

import collections
import math

PROGRESS_M = 0.10      # the goal this much nearer is progress
WANDER_M = 0.50        # so is getting this far from the last point of progress (a detour)
STALL_TRAVEL_M = 0.06  # commanded travel that must show in odometry …
STALL_TURN_RAD = 0.5   # … or commanded turning
STALL_SHARE = 0.25     # … at least this share of it


class ProgressWatch:
    """Fed once per command period in AUTO; :meth:`update` returns why the robot is stuck,
    or None.  :meth:`reset` when AUTO is (re)engaged."""

    def __init__(self, stuck_after_s: float, stall_window_s: float):
        self.stuck_after_s = stuck_after_s
        self.stall_window_s = stall_window_s
        self.reset()

    def reset(self) -> None:
        self._best: float | None = None       # nearest goal distance so far
        self._best_t = 0.0                    # when it was reached
        self._mark: tuple[float, float, float] | None = None  # t, x, y of the last progress
        self._samples: collections.deque = collections.deque()  # t, pose, speed, turn

    def update(self, t: float, pose, speed_mm_s: float, turn_mrad_s: float,
               goal_distance: float) -> str | None:
        x, y, _ = pose
        if self._mark is None or self._best is None or goal_distance < self._best - PROGRESS_M:
            self._best, self._best_t, self._mark = goal_distance, t, (t, x, y)
        elif t - self._best_t > 2 * self.stuck_after_s:
            return f"no progress toward the goal for {t - self._best_t:.0f} s"
        elif math.hypot(x - self._mark[1], y - self._mark[2]) > WANDER_M:
            self._mark = (t, x, y)
        elif t - self._mark[0] > self.stuck_after_s:
            return f"no progress toward the goal for {t - self._mark[0]:.0f} s"
        return self._stalled(t, pose, speed_mm_s, turn_mrad_s)

    def _stalled(self, t, pose, speed_mm_s, turn_mrad_s) -> str | None:
        s = self._samples
        s.append((t, pose, abs(speed_mm_s) / 1000.0, abs(turn_mrad_s) / 1000.0))
        while len(s) > 2 and t - s[1][0] >= self.stall_window_s:
            s.popleft()
        if t - s[0][0] < self.stall_window_s:
            return None
        travel = turn = moved = turned = 0.0
        for (t0, (x0, y0, h0), v, w), (t1, (x1, y1, h1), _, _) in zip(s, list(s)[1:], strict=False):
            travel += v * (t1 - t0)          # commanded
            turn += w * (t1 - t0)
            moved += math.hypot(x1 - x0, y1 - y0)   # done: path length, so shuttling counts
            turned += abs(math.remainder(h1 - h0, math.tau))
        if travel >= STALL_TRAVEL_M and moved < STALL_SHARE * travel:
            return (f"stalled: commanded {travel * 100:.0f} cm in {self.stall_window_s:.1f} s, "
                    f"moved {moved * 100:.0f} cm (pushing against something?)")
        if turn >= STALL_TURN_RAD and turned < STALL_SHARE * turn:
            return f"stalled: commanded {turn:.1f} rad of turning, turned {turned:.2f} rad"
        return None
