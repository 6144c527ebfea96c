"""The perception timeline: which real objects exist at time t, where, and how they are sensed.

``world_objects(t)``: the objects with appear_at <= t < vanish_at, each at
position + velocity (t - appear_at) (ground truth). ``snapshot(t)``: their SSVs as perception
reports them, the hand-made ones moved with the object or a conservative fit
(``perception_stub.ssv_fit``), as the world was at t - latency, with noise: each core point moved
by e ~ N(0, sigma^2 I) clipped to |e| <= k sigma and the radius grown by k sigma, which keeps the
SSV conservative. The draws depend only on (seed, object id, stamp): a snapshot is a pure
function of t and ``frame`` (world or the robot's odometry frame,
``perception_stub.odometry_frame``). ``events`` and ``next_change`` tell the process when to
publish. Why the noise is conservative: docs/perception.md, "What perception senses"."""

from __future__ import annotations

import bisect
import math
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from perception_stub.odometry_frame import FrameMap
from perception_stub.ssv_fit import fit_local
from rt_core.model.obstacle_motion import moving
from rt_core.model.ssv_model import SSV
from rt_core.world.objects import RealObject


def content_time(t: float) -> float:
    """The time whose world a snapshot published at group time t shows: t, and 0 before 0.
    Perception publishes from the start message on, up to 3 s before group time 0
    (``deploy.launch``), so that the controller and the planner hold the world of the start
    before the first cycle (a crowded world's thousands of obstacles cannot be applied in the
    loop's slack at once: docs/world.md); the objects of a scenario appear at 0 at the earliest."""
    return t if t > 0.0 else 0.0


class TimelineError(ValueError):
    """Bad timeline parameters or operations; the message names the parameter or object."""


@dataclass(frozen=True)
class SensedObstacle:
    """One obstacle as perception reports it: its SSVs (in the timeline's frame), the time they
    show, their origin."""

    id: str
    ssvs: tuple[SSV, ...]
    stamp: float
    source: str  # "hand" (the scenario's SSVs) or "fit"
    #: m/s in the timeline's frame, as perception estimates it (``Timeline.velocity``); None:
    #: standing, or not estimated
    velocity: tuple[float, float, float] | None = None

    def to_message(self) -> dict[str, Any]:
        """An item of a ``lola/env/obstacles`` snapshot: id, parts, stamp (and velocity)."""
        item: dict[str, Any] = {
            "id": self.id,
            "parts": [
                {"type": s.kind, "points": s.points.tolist(), "radius": s.radius} for s in self.ssvs
            ],
            "stamp": self.stamp,
        }
        if self.velocity is not None:
            item["velocity"] = list(self.velocity)
        return item

    @property
    def moving_ssvs(self) -> tuple[SSV, ...]:
        """The SSVs as receivers decode them: with the velocity, a ``MovingSSVs``."""
        return moving(self.ssvs, self.stamp, self.velocity)


@dataclass(frozen=True)
class Snapshot:
    """Everything perception reports at time t."""

    t: float
    obstacles: tuple[SensedObstacle, ...]

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(o.id for o in self.obstacles)

    def message_fields(self) -> dict[str, Any]:
        """The body of a ``lola/env/obstacles`` message (without schema, t and source)."""
        return {"obstacles": [o.to_message() for o in self.obstacles]}


@dataclass(frozen=True)
class Event:
    """A change perception should publish: at time t, object ``id`` appeared, moved or vanished."""

    t: float
    kind: str  # "appear" | "move" | "vanish"
    id: str


def _nonneg(name: str, value: float) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or value < 0.0
    ):
        raise TimelineError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


class Timeline:
    """A scenario's real objects over time, and perception's view of them."""

    def __init__(
        self,
        objects: Iterable[RealObject] = (),
        *,
        latency: float = 0.0,
        noise_std: float = 0.0,
        noise_clip: float = 3.0,
        seed: int = 0,
        use_hand_made: bool = True,
        max_ssvs: int = 2,
        target_excess: float = 0.0,
        velocity_window: float = 0.0,
    ) -> None:
        self.latency = _nonneg("latency", latency)
        self.velocity_window = _nonneg("velocity_window", velocity_window)
        self.noise_std = _nonneg("noise_std", noise_std)
        self.noise_clip = _nonneg("noise_clip", noise_clip)
        if self.noise_clip == 0.0 and self.noise_std > 0.0:
            raise TimelineError("noise_clip must be > 0 when noise_std > 0")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise TimelineError(f"seed must be an integer >= 0, got {seed!r}")
        self.seed = seed
        self.use_hand_made = bool(use_hand_made)
        self.max_ssvs = max_ssvs
        self.target_excess = target_excess
        self._objects: dict[str, RealObject] = {}
        self._local_fits: dict[str, tuple[SSV, ...]] = {}
        #: counts the changes of the set of objects: what is kept of it (sorted ids, change times,
        #: the noiseless SSVs of static objects) is valid for one version
        self.version = 0
        self._ids: tuple[int, list[str]] = (-1, [])
        self._times: tuple[int, list[float]] = (-1, [])
        self._static_ssvs: dict[str, tuple[RealObject, tuple[SSV, ...]]] = {}
        #: the map into the frame obstacles are reported in (None: the world frame) and its count
        #: of changes: what is kept of sensed SSVs is valid for one frame version
        self.frame: FrameMap | None = None
        self.frame_version = 0
        for o in objects:
            self.add(o)

    @classmethod
    def from_scenario(cls, scenario: Any, **kwargs: Any) -> Timeline:
        """A timeline over ``scenario.objects`` (an rt_core.world.scenario.Scenario)."""
        return cls(scenario.objects, **kwargs)

    # ---- the set of objects ---------------------------------------------------------------------

    @property
    def objects(self) -> tuple[RealObject, ...]:
        return tuple(self._objects.values())

    def add(self, obj: RealObject) -> None:
        """Add an object (e.g. one that arrived at run time); its id must be new."""
        if not isinstance(obj, RealObject):
            raise TimelineError(f"expected a RealObject, got {type(obj).__name__}")
        if obj.id in self._objects:
            raise TimelineError(f"object {obj.id!r} is already on the timeline")
        self._objects[obj.id] = obj
        self.version += 1
        if obj.ssv is None or not self.use_hand_made:
            self._local_fits[obj.id] = fit_local(
                obj.shape, obj.size, self.max_ssvs, self.target_excess
            ).ssvs

    def end(self, object_id: str, t: float) -> None:
        """Let object ``object_id`` vanish at time t (if it has not vanished earlier)."""
        obj = self._objects.get(object_id)
        if obj is None:
            raise TimelineError(f"no object {object_id!r} on the timeline")
        if t <= obj.appear_at:
            del self._objects[object_id]
            self._local_fits.pop(object_id, None)
            self._static_ssvs.pop(object_id, None)
            self.version += 1
        elif t < obj.vanish_at:
            self._objects[object_id] = replace(obj, vanish_at=float(t))
            self.version += 1

    def get(self, object_id: str) -> RealObject | None:
        return self._objects.get(object_id)

    def sorted_ids(self) -> list[str]:
        """Every object's id, sorted (kept for the version)."""
        if self._ids[0] != self.version:
            self._ids = (self.version, sorted(self._objects))
        return self._ids[1]

    def set_frame(self, frame: FrameMap | None) -> None:
        """Report obstacles mapped by ``frame`` from now on (``perception_stub.odometry_frame``)."""
        self.frame = frame
        self.frame_version += 1

    def follow_frame(self, new: FrameMap, tolerance: float) -> bool:
        """Map by ``new`` from now on if it moves a point near the robot by more than
        ``tolerance`` from the map in use (``FrameMap.shift``); True: re-mapped."""
        old = self.frame if self.frame is not None else FrameMap.identity()
        if new.shift(old) <= tolerance:
            return False
        self.set_frame(new)
        return True

    def in_frame(self, ssvs: Iterable[SSV]) -> tuple[SSV, ...]:
        """World-frame SSVs in the frame obstacles are reported in (rigid: radii unchanged)."""
        if self.frame is None:
            return tuple(ssvs)
        return tuple(SSV(s.kind, self.frame.apply(s.points), s.radius) for s in ssvs)

    # ---- the world ------------------------------------------------------------------------------

    def world_objects(self, t: float) -> list[RealObject]:
        """The true objects that exist at t, each moved to its pose at t (sorted by id)."""
        return [o.at(t) for _, o in sorted(self._objects.items()) if o.exists_at(t)]

    def world_message_fields(self, t: float) -> dict[str, Any]:
        """The body of a ``lola/world/objects`` message at t (without schema, t and source)."""
        return {
            "objects": [o.to_message(t) for _, o in sorted(self._objects.items()) if o.exists_at(t)]
        }

    # ---- perception -----------------------------------------------------------------------------

    def true_ssvs(self, object_id: str, t: float) -> tuple[SSV, ...]:
        """The noiseless SSVs of an object at world time t: hand-made ones moved by v
        (t - appear_at), or its local fit placed at its pose at t."""
        obj = self._objects[object_id]
        static = not np.any(obj.velocity != 0.0)
        if static:  # the same at every t: built once per object
            kept = self._static_ssvs.get(object_id)
            if kept is not None and kept[0] is obj:
                return kept[1]
        if obj.id not in self._local_fits:
            shift = obj.velocity * (t - obj.appear_at)
            out = tuple(SSV(s.kind, s.points + shift, s.radius) for s in obj.ssv or ())
        else:
            R, p = obj.rotation, obj.position_at(t)
            out = tuple(s.transformed(R, p) for s in self._local_fits[obj.id])
        if static:
            self._static_ssvs[object_id] = (obj, out)
        return out

    def _noisy(self, object_id: str, stamp: float, ssvs: tuple[SSV, ...]) -> tuple[SSV, ...]:
        if self.noise_std == 0.0:
            return ssvs
        key = [self.seed, zlib.crc32(object_id.encode()), int(round(stamp * 1e6)) & 0xFFFFFFFFFFFF]
        rng = np.random.default_rng(key)
        bound = self.noise_clip * self.noise_std
        out = []
        for s in ssvs:
            e = rng.normal(0.0, self.noise_std, s.points.shape)
            n = np.linalg.norm(e, axis=1, keepdims=True)
            e *= np.minimum(1.0, bound / np.maximum(n, 1e-300))
            out.append(SSV(s.kind, s.points + e, s.radius + bound))
        return tuple(out)

    def snapshot(self, t: float) -> Snapshot:
        """What perception reports at time t: the objects existing at t - latency, their SSVs at
        that time, with noise (sorted by id)."""
        stamp = t - self.latency
        sensed = []
        for oid in self.sorted_ids():
            if self._objects[oid].exists_at(stamp):
                sensed.append(self.sensed(oid, stamp))
        return Snapshot(float(t), tuple(sensed))

    def sensed(self, object_id: str, stamp: float) -> SensedObstacle:
        """One object as perception reports it for the world at ``stamp`` (it must exist then)."""
        src = "fit" if object_id in self._local_fits else "hand"
        ssvs = self._sensing(object_id, stamp)
        return SensedObstacle(object_id, ssvs, stamp, src, self.velocity(object_id, stamp, ssvs))

    def _sensing(self, object_id: str, stamp: float) -> tuple[SSV, ...]:
        """The object's SSVs as sensed for the world at ``stamp``: in the reporting frame, noisy."""
        return self._noisy(object_id, stamp, self.in_frame(self.true_ssvs(object_id, stamp)))

    def velocity(
        self, object_id: str, stamp: float, ssvs: tuple[SSV, ...] | None = None
    ) -> tuple[float, float, float] | None:
        """Perception's estimate of an object's velocity at ``stamp``: the displacement of the
        mean of its sensed core points over the last ``velocity_window`` (shorter since it
        appeared, none under a tenth of the window or with the window 0), a finite difference of
        two sensings, noise and all. A standing object's sensings are the same without noise:
        None."""
        obj = self._objects[object_id]
        w = min(self.velocity_window, stamp - obj.appear_at)
        if not w >= 0.1 * self.velocity_window or w <= 0.0:
            return None
        if self.noise_std == 0.0 and not np.any(obj.velocity != 0.0):
            return None
        if ssvs is None:
            ssvs = self._sensing(object_id, stamp)
        then = self._sensing(object_id, stamp - w)
        d = np.mean(np.concatenate([s.points for s in ssvs]), axis=0) - np.mean(
            np.concatenate([s.points for s in then]), axis=0
        )
        v = d / w
        return None if not np.any(v != 0.0) else (float(v[0]), float(v[1]), float(v[2]))

    def events(self, t0: float, t1: float) -> list[Event]:
        """Changes perception sees in (t0, t1]: appearances and vanishings at their (delayed) times,
        and a "move" at t1 for every moving object it sees during the interval. Sorted by time."""
        if not t1 >= t0:
            raise TimelineError(f"events needs t0 <= t1, got t0 = {t0}, t1 = {t1}")
        L = self.latency
        out: list[Event] = []
        for oid, obj in sorted(self._objects.items()):
            a, v = obj.appear_at + L, obj.vanish_at + L
            if t0 < a <= t1:
                out.append(Event(a, "appear", oid))
            if t0 < v <= t1:
                out.append(Event(v, "vanish", oid))
            seen = a <= t1 and v > t0  # [a, v) meets (t0, t1]
            if seen and np.any(obj.velocity != 0.0) and t1 > t0:
                out.append(Event(float(t1), "move", oid))
        out.sort(key=lambda e: (e.t, ("appear", "move", "vanish").index(e.kind), e.id))
        return out

    def next_change(self, t: float) -> float:
        """The earliest perceived appearance or vanishing strictly after t (inf if none)."""
        times = self._change_times()
        k = bisect.bisect_right(times, t)
        return times[k] if k < len(times) else math.inf

    def change_times(self) -> list[float]:
        """Every finite perceived appearance and vanishing time, sorted, without repeats."""
        return list(self._change_times())

    def _change_times(self) -> list[float]:
        if self._times[0] != self.version:
            times = {
                x + self.latency for o in self._objects.values() for x in (o.appear_at, o.vanish_at)
            }
            self._times = (self.version, sorted(x for x in times if math.isfinite(x)))
        return self._times[1]


def sensed_ssvs(snapshot: Snapshot) -> dict[str, Sequence[SSV]]:
    """Obstacle id -> SSVs of a snapshot."""
    return {o.id: o.ssvs for o in snapshot.obstacles}
