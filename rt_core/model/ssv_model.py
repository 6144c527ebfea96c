"""The robot's swept-sphere-volume (SSV) collision model: data types and the validating loader.

An SSV is a core (a point, a line segment or a triangle) swept by a sphere of radius r
(method.md section 1). Each robot segment (a rigid link, named after its MJCF body) carries a
few SSVs given in the link frame. The file also lists the self-collision pairs, the segments
paired with obstacles, and the whole-robot bounding line (BBL).

Errors name the file, the segment and the field, e.g.
``lola_ssv.toml: segment 'r_foot' ssv[1].radius: must be a finite number > 0, got -0.03``; a
file's every problem is listed at once (the first ``MAX_ERRORS``, one per line).
"""

from __future__ import annotations

import math
import reprlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomllib

from rt_core.config.typed import listed

SCHEMA = "lola.ssv/1"
MODEL_DIR = Path(__file__).resolve().parent
DEFAULT_SSV_FILE = MODEL_DIR / "lola_ssv.toml"

#: number of core points of each SSV type
CORE_POINTS = {"point": 1, "line": 2, "triangle": 3}
#: |coordinate| of a core point, m: the bound of the message schemas (``messages.MAX_COORD``);
#: farther is a unit or frame error, and near 1e308 the distance computations overflow
MAX_COORD = 1.0e4
#: radius of an SSV, m: the bound of the message schemas' ``ssv_part.radius``
MAX_RADIUS = 100.0


class SSVModelError(ValueError):
    """A collision-model file is malformed: ``errors`` holds every problem found, each naming file,
    segment and field; the message lists the first ``MAX_ERRORS``, one per line."""

    def __init__(self, message: str | list[str], source: str = "") -> None:
        self.errors = [message] if isinstance(message, str) else list(message)
        super().__init__(listed(self.errors, source or "collision model"))


@dataclass(frozen=True)
class SSV:
    """One swept-sphere volume: ``kind`` (point, line, triangle), ``points`` (k x 3), ``radius``."""

    kind: str
    points: np.ndarray
    radius: float

    def __post_init__(self) -> None:
        if self.kind not in CORE_POINTS:
            raise SSVModelError(f"unknown SSV type {self.kind!r}")
        pts = np.asarray(self.points, dtype=float)
        if pts.shape != (CORE_POINTS[self.kind], 3):
            raise SSVModelError(
                f"{self.kind} SSV needs {CORE_POINTS[self.kind]} points of 3 coordinates"
            )
        if not np.all(np.isfinite(pts)):
            raise SSVModelError("SSV points must be finite")
        if not (math.isfinite(self.radius) and self.radius >= 0.0):
            raise SSVModelError(f"SSV radius must be finite and >= 0, got {self.radius}")
        pts.setflags(write=False)
        object.__setattr__(self, "points", pts)

    @classmethod
    def validated(cls, kind: str, points: np.ndarray, radius: float) -> SSV:
        """An SSV of values a message schema has already checked (a known kind, a float64 array
        of its number of points by 3, finite, a finite radius >= 0), without checking them
        again: the checks of ``__post_init__`` cost most of building a 5,000-obstacle
        snapshot's SSVs. ``points`` becomes read-only and is kept, not copied; anything but a
        float64 array goes through the checks."""
        if type(points) is not np.ndarray or points.dtype != np.float64:
            return cls(kind, points, radius)
        s = object.__new__(cls)
        points.setflags(write=False)
        object.__setattr__(s, "kind", kind)
        object.__setattr__(s, "points", points)
        object.__setattr__(s, "radius", radius)
        return s

    def transformed(self, rotation: np.ndarray, translation: np.ndarray) -> SSV:
        """The same SSV with its core points mapped by p -> R p + t."""
        return SSV(self.kind, self.points @ np.asarray(rotation).T + translation, self.radius)


def _key(s: SSV) -> tuple:
    k = s.__dict__.get("_key")
    if k is None:  # kept on the (immutable) SSV: a repeated snapshot's SSVs are the same objects
        k = (s.kind, np.asarray(s.points, dtype=float).tobytes(), float(s.radius))
        object.__setattr__(s, "_key", k)
    return k


def ssvs_key(ssvs: Sequence[SSV]) -> tuple:
    """A hashable, comparable form of a list of SSVs (kinds, exact points, radii): equal keys mean
    the same geometry, so a changed obstacle can be told from a repeated one without comparing
    arrays."""
    return tuple(map(_key, ssvs))


@dataclass(frozen=True)
class Segment:
    """A rigid link of the robot and its SSVs, points in the link frame."""

    name: str
    ssvs: tuple[SSV, ...]


@dataclass(frozen=True)
class BoundingLine:
    """The whole-robot bounding line-SSV: fixed in ``segment``'s frame, radius per evaluation."""

    segment: str
    points: np.ndarray  # 2 x 3, link frame


@dataclass(frozen=True)
class SSVModel:
    """The whole collision model as loaded from one file."""

    segments: dict[str, Segment]
    self_pairs: tuple[tuple[str, str], ...]
    obstacle_segments: tuple[str, ...]
    bbl: BoundingLine
    source: str = field(default="<memory>")

    @property
    def element_count(self) -> int:
        return sum(len(s.ssvs) for s in self.segments.values())


_SHOWN = reprlib.Repr()
_SHOWN.maxstring = _SHOWN.maxother = 80
_SHOWN.maxlist = _SHOWN.maxtuple = 8
_SHOWN.maxdict = 6
_SHOWN.maxlevel = 3


def shown(value: object) -> str:
    """``value`` for an error message, at most about 100 characters.

    Why not ``repr``: a file may hold a list of 100,000 points or a 64 KiB string, and the repr of
    that in the message costs more than the check (and floods the log that shows it).
    """
    try:
        return _SHOWN.repr(value)
    except ValueError:  # an integer of more than 4,300 digits has no decimal repr
        return f"<{type(value).__name__} too large to show>"


def _finite_number(x: object) -> bool:
    """A number (not a bool) that is finite as a float.

    TOML integers have no size limit: ``math.isfinite(10**400)`` raises OverflowError, so an
    integer beyond the float range counts as not finite here.
    """
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return False
    try:
        return math.isfinite(x)
    except OverflowError:
        return False


def _finite_vec3_list(
    value: object, n: int, path: str, where: str, errs: list[str]
) -> np.ndarray | None:
    """``n`` points of 3 finite coordinates within +-MAX_COORD; None (problems added) otherwise."""
    if not isinstance(value, list) or len(value) != n:
        errs.append(f"{path}: {where}: must be a list of {n} points [x, y, z], got {shown(value)}")
        return None
    ok = True
    for i, p in enumerate(value):
        if not isinstance(p, list) or len(p) != 3 or not all(_finite_number(c) for c in p):
            errs.append(f"{path}: {where}[{i}]: must be 3 finite numbers, got {shown(p)}")
            ok = False
        elif any(abs(c) > MAX_COORD for c in p):
            errs.append(
                f"{path}: {where}[{i}]: coordinates must be within +-{MAX_COORD:g} m, "
                f"got {shown(p)}"
            )
            ok = False
    return np.array(value, dtype=float) if ok else None


def parse_ssv(raw: object, path: str, where: str) -> SSV:
    """One SSV from its table form {type, points, radius}; SSVModelError listing every problem,
    each naming ``path`` and ``where``."""
    errs: list[str] = []
    ssv = ssv_problems(raw, path, where, errs)
    if ssv is None:
        raise SSVModelError(errs, path)
    return ssv


def ssv_problems(raw: object, path: str, where: str, errs: list[str]) -> SSV | None:
    """The SSV of the table ``raw``, or None with every problem appended to ``errs`` (lines
    "<path>: <where>...: <what>")."""
    n = len(errs)

    def fail(at: str, msg: str) -> None:
        errs.append(f"{path}: {at}: {msg}")

    if not isinstance(raw, dict):
        fail(where, f"must be a table {{type, points, radius}}, got {shown(raw)}")
        return None
    for key in sorted(set(raw) - {"type", "points", "radius"}, key=str):
        fail(f"{where}.{key}", "unknown key")
    kind = raw.get("type")
    pts = None
    if not isinstance(kind, str) or kind not in CORE_POINTS:  # a TOML array or table: unhashable
        fail(f"{where}.type", f"must be one of {sorted(CORE_POINTS)}, got {shown(kind)}")
    elif "points" not in raw:
        fail(f"{where}.points", "missing")
    else:
        pts = _finite_vec3_list(raw["points"], CORE_POINTS[kind], path, f"{where}.points", errs)
    r = raw.get("radius")
    if not _finite_number(r) or r <= 0.0:
        fail(f"{where}.radius", f"must be a finite number > 0, got {shown(r)}")
    elif r > MAX_RADIUS:
        fail(f"{where}.radius", f"must be <= {MAX_RADIUS:g} m, got {shown(r)}")
    if pts is not None and kind == "line" and np.linalg.norm(pts[1] - pts[0]) < 1e-9:
        fail(f"{where}.points", "a line needs two distinct points (use a point SSV)")
    if pts is not None and kind == "triangle":
        if np.linalg.norm(np.cross(pts[1] - pts[0], pts[2] - pts[0])) < 1e-12:
            fail(f"{where}.points", "the triangle's points are collinear")
    if len(errs) > n:
        return None
    return SSV(kind, pts, float(r))


def load_ssv_model(
    path: str | Path = DEFAULT_SSV_FILE,
    parent_of: Mapping[str, str | None] | None = None,
) -> SSVModel:
    """Load and validate a collision-model file.

    ``parent_of`` maps each body name of the kinematic model to its parent body's name (None for
    the root). When given, every segment must name a body and no self pair may join a body with
    its parent or child (adjacent links always touch at their joint).
    """
    path = Path(path)
    name = path.name
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SSVModelError(f"{path}: no such collision-model file") from None
    except tomllib.TOMLDecodeError as exc:
        raise SSVModelError(f"{name}: not valid TOML: {exc}") from None
    errs: list[str] = []

    def fail(where: str, msg: str) -> None:
        errs.append(f"{name}: {where}: {msg}")

    for key in sorted(set(raw) - {"schema", "segment", "self_pairs", "obstacle_segments", "bbl"}):
        fail(key, "unknown key")
    if raw.get("schema") != SCHEMA:
        fail("schema", f"must be {SCHEMA!r}, got {shown(raw.get('schema'))}")

    segments: dict[str, Segment] = {}
    named: set[str] = set()  # every segment name given, also of segments with problems
    raw_segments = raw.get("segment")
    if not isinstance(raw_segments, list) or not raw_segments:
        fail("segment", "at least one [[segment]] table is needed")
        raw_segments = []
    for i, seg in enumerate(raw_segments):
        if not isinstance(seg, dict):
            fail(f"segment[{i}]", "must be a table")
            continue
        seg_name = seg.get("name")
        if not isinstance(seg_name, str) or not seg_name:
            fail(f"segment[{i}].name", f"must be a non-empty string, got {shown(seg_name)}")
            continue
        where = f"segment {seg_name!r}"
        n = len(errs)
        for key in sorted(set(seg) - {"name", "ssv"}, key=str):
            fail(f"{where} {key}", "unknown key")
        if seg_name in named:
            fail(f"{where} name", "duplicate segment")
        named.add(seg_name)
        if parent_of is not None and seg_name not in parent_of:
            fail(f"{where} name", "names no body of the kinematic model")
        raw_ssvs = seg.get("ssv")
        if not isinstance(raw_ssvs, list) or not raw_ssvs:
            fail(f"{where} ssv", "must be a non-empty list of SSVs")
            continue
        ssvs = [ssv_problems(s, name, f"{where} ssv[{j}]", errs) for j, s in enumerate(raw_ssvs)]
        if len(errs) == n:
            segments[seg_name] = Segment(seg_name, tuple(ssvs))

    pairs: list[tuple[str, str]] = []
    raw_pairs = raw.get("self_pairs", [])
    if not isinstance(raw_pairs, list):
        fail("self_pairs", "must be a list of [segment, segment]")
        raw_pairs = []
    seen: set[frozenset[str]] = set()
    for i, pair in enumerate(raw_pairs):
        where = f"self_pairs[{i}]"
        if (
            not isinstance(pair, list)
            or len(pair) != 2
            or not all(isinstance(p, str) for p in pair)
        ):
            fail(where, f"must be [segment, segment], got {shown(pair)}")
            continue
        a, b = pair
        unknown = [s for s in (a, b) if s not in named]
        for s in unknown:
            fail(where, f"unknown segment {s!r}")
        if unknown:
            continue
        if a == b:
            fail(where, f"pairs segment {a!r} with itself")
        elif parent_of is not None and (parent_of.get(a) == b or parent_of.get(b) == a):
            fail(where, f"{a!r} and {b!r} are adjacent links")
        elif frozenset((a, b)) in seen:
            fail(where, f"duplicate pair {a!r}-{b!r}")
        else:
            seen.add(frozenset((a, b)))
            pairs.append((a, b))

    obst = raw.get("obstacle_segments", [])
    if not isinstance(obst, list) or not all(isinstance(s, str) for s in obst):
        fail("obstacle_segments", "must be a list of segment names")
        obst = []
    for s in obst:
        if s not in named:
            fail("obstacle_segments", f"unknown segment {s!r}")
    if len(set(obst)) != len(obst):
        fail("obstacle_segments", "lists a segment twice")

    raw_bbl = raw.get("bbl")
    bbl_pts = None
    if not isinstance(raw_bbl, dict):
        fail("bbl", "a [bbl] table {segment, points} is needed")
    else:
        bbl_seg = raw_bbl.get("segment")
        if not isinstance(bbl_seg, str) or bbl_seg not in named:
            fail("bbl.segment", f"unknown segment {shown(bbl_seg)}")
        bbl_pts = _finite_vec3_list(raw_bbl.get("points"), 2, name, "bbl.points", errs)
    if errs:
        raise SSVModelError(errs, name)
    assert isinstance(raw_bbl, dict) and bbl_pts is not None
    bbl_pts.setflags(write=False)

    return SSVModel(
        segments=segments,
        self_pairs=tuple(pairs),
        obstacle_segments=tuple(obst),
        bbl=BoundingLine(raw_bbl["segment"], bbl_pts),
        source=str(path),
    )
