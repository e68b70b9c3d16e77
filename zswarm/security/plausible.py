"""Cheap plausibility checks on the States an agent reads, on by default.

Three things no honest agent can say, checked from the sender's own recent
States: a pose farther than v_a per tick from its previous one (`pose`,
with `slack` for a robot's localisation noise), and its own sighting, or
under share=own its offer, farther than rho from its pose at that tick
(`sighting`). docs/deployment.md, "Sightings an agent cannot have made" and
"Security: keys, records and costs"; docs/wire.md, "Validation and the
refusal counters".
"""

from __future__ import annotations

from zswarm.params import Params
from zswarm.wire import NONE_STAMP, State, WireError

Point = tuple[float, float]
HISTORY = 64  # poses kept per sender: sightings older than this are not checked against one


class Plausibility:
    def __init__(self, params: Params, slack: float = 0.0, poses: bool = True) -> None:
        # A robot's pose comes from its own localisation (noise, its own
        # limits): in hardware mode the v_a bound is no rule, so `poses=False`.
        self.check_poses = poses
        self.step = params.v_agent
        self.rho2 = params.radius * params.radius
        self.own_share = params.share == "own"
        # Relative slack covers the world's speed tolerance and rounding of x + v.
        self.slack = slack + 1e-9 * params.arena
        self.poses: dict[int, dict[int, Point]] = {}
        self.newest: dict[int, int] = {}

    def check(self, st: State) -> None:
        """Raise WireError('pose' or 'sighting') for a State no honest agent sends."""
        i, t = st.id, st.t
        poses = self.poses.get(i)
        if poses is None:
            poses = self.poses[i] = {}
        newest = self.newest.get(i, -1)
        # A late or repeated State too: its pose lies within reach of the newest.
        if newest >= 0 and self.check_poses:
            q0, q1 = poses[newest]
            dx, dy = st.x[0] - q0, st.x[1] - q1
            reach = self.step * abs(t - newest) * (1.0 + 1e-6) + self.slack
            if dx * dx + dy * dy > reach * reach:
                moved = (dx * dx + dy * dy) ** 0.5
                gap = abs(t - newest)
                raise WireError("pose", f"agent {i} moved {moved:.4g} in {gap} tick(s), beyond v_a")
        self._sighted(st, st.own, poses)
        if self.own_share and st.offer != st.own:  # it offers its own sighting: the same check
            self._sighted(st, st.offer, poses)
        if t > newest:
            poses[t] = st.x
            self.newest[i] = t
            if len(poses) > HISTORY:
                # Poses go in only at a newer tick, so the first key is the oldest.
                del poses[next(iter(poses))]

    def _sighted(self, st: State, memory: tuple[float, float, int], poses: dict[int, Point]) -> None:
        p0, p1, s = memory
        if s == NONE_STAMP:
            return
        at = st.x if s == st.t else poses.get(s)
        if at is not None:
            dx, dy = p0 - at[0], p1 - at[1]
            if dx * dx + dy * dy > self.rho2:
                raise WireError("sighting", f"agent {st.id}'s sighting of tick {s} lies beyond rho of it")

    def forget(self) -> None:
        """The receiver's world restarted (its tick went back): every sender starts afresh."""
        self.poses.clear()
        self.newest.clear()
