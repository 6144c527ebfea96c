"""The robot's swept-sphere-volume (SSV) collision model: data types and the validating loader.

An SSV is a core (a point, a line segment or a triangle) swept by a sphere of radius r
(method.md section 1). Each robot segment (a rigid link, named after its MJCF body) carries a
few SSVs given in the link frame. The file also lists the self-collision pairs, the segments
paired with obstacles, and the whole-robot bounding line (BBL).

Errors name the file, the segment and the field, e.g.
``lola_ssv.toml: segment 'r_foot' ssv[1].radius: must be a finite number > 0, got -0.03``.
"""

from __future__ import annotations

import math
import reprlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomllib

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
    """A collision-model file is malformed; the message names file, segment and field."""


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
        snapshot's SSVs. ``points`` becomes read-only and is kept, not copied."""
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


def _fail(path: str, where: str, msg: str) -> SSVModelError:
    return SSVModelError(f"{path}: {where}: {msg}")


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


def _finite_vec3_list(value: object, n: int, path: str, where: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) != n:
        raise _fail(path, where, f"must be a list of {n} points [x, y, z], got {shown(value)}")
    for i, p in enumerate(value):
        if not isinstance(p, list) or len(p) != 3 or not all(_finite_number(c) for c in p):
            raise _fail(path, f"{where}[{i}]", f"must be 3 finite numbers, got {shown(p)}")
        if any(abs(c) > MAX_COORD for c in p):
            raise _fail(
                path,
                f"{where}[{i}]",
                f"coordinates must be within +-{MAX_COORD:g} m, got {shown(p)}",
            )
    return np.array(value, dtype=float)


def parse_ssv(raw: object, path: str, where: str) -> SSV:
    """One SSV from its table form {type, points, radius}; errors name ``path`` and ``where``."""
    if not isinstance(raw, dict):
        raise _fail(path, where, f"must be a table {{type, points, radius}}, got {shown(raw)}")
    unknown = set(raw) - {"type", "points", "radius"}
    if unknown:
        raise _fail(path, f"{where}.{sorted(unknown)[0]}", "unknown key")
    kind = raw.get("type")
    if not isinstance(kind, str) or kind not in CORE_POINTS:  # a TOML array or table is unhashable
        raise _fail(
            path, f"{where}.type", f"must be one of {sorted(CORE_POINTS)}, got {shown(kind)}"
        )
    if "points" not in raw:
        raise _fail(path, f"{where}.points", "missing")
    pts = _finite_vec3_list(raw["points"], CORE_POINTS[kind], path, f"{where}.points")
    r = raw.get("radius")
    if not _finite_number(r) or r <= 0.0:
        raise _fail(path, f"{where}.radius", f"must be a finite number > 0, got {shown(r)}")
    if r > MAX_RADIUS:
        raise _fail(path, f"{where}.radius", f"must be <= {MAX_RADIUS:g} m, got {shown(r)}")
    if kind == "line" and np.linalg.norm(pts[1] - pts[0]) < 1e-9:
        raise _fail(path, f"{where}.points", "a line needs two distinct points (use a point SSV)")
    if kind == "triangle" and np.linalg.norm(np.cross(pts[1] - pts[0], pts[2] - pts[0])) < 1e-12:
        raise _fail(path, f"{where}.points", "the triangle's points are collinear")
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

    unknown = set(raw) - {"schema", "segment", "self_pairs", "obstacle_segments", "bbl"}
    if unknown:
        raise _fail(name, sorted(unknown)[0], "unknown key")
    if raw.get("schema") != SCHEMA:
        raise _fail(name, "schema", f"must be {SCHEMA!r}, got {shown(raw.get('schema'))}")

    segments: dict[str, Segment] = {}
    raw_segments = raw.get("segment")
    if not isinstance(raw_segments, list) or not raw_segments:
        raise _fail(name, "segment", "at least one [[segment]] table is needed")
    for i, seg in enumerate(raw_segments):
        if not isinstance(seg, dict):
            raise _fail(name, f"segment[{i}]", "must be a table")
        seg_name = seg.get("name")
        if not isinstance(seg_name, str) or not seg_name:
            raise _fail(
                name, f"segment[{i}].name", f"must be a non-empty string, got {shown(seg_name)}"
            )
        where = f"segment {seg_name!r}"
        unknown = set(seg) - {"name", "ssv"}
        if unknown:
            raise _fail(name, f"{where} {sorted(unknown)[0]}", "unknown key")
        if seg_name in segments:
            raise _fail(name, f"{where} name", "duplicate segment")
        if parent_of is not None and seg_name not in parent_of:
            raise _fail(name, f"{where} name", "names no body of the kinematic model")
        raw_ssvs = seg.get("ssv")
        if not isinstance(raw_ssvs, list) or not raw_ssvs:
            raise _fail(name, f"{where} ssv", "must be a non-empty list of SSVs")
        ssvs = tuple(parse_ssv(s, name, f"{where} ssv[{j}]") for j, s in enumerate(raw_ssvs))
        segments[seg_name] = Segment(seg_name, ssvs)

    pairs: list[tuple[str, str]] = []
    raw_pairs = raw.get("self_pairs", [])
    if not isinstance(raw_pairs, list):
        raise _fail(name, "self_pairs", "must be a list of [segment, segment]")
    seen: set[frozenset[str]] = set()
    for i, pair in enumerate(raw_pairs):
        where = f"self_pairs[{i}]"
        if (
            not isinstance(pair, list)
            or len(pair) != 2
            or not all(isinstance(p, str) for p in pair)
        ):
            raise _fail(name, where, f"must be [segment, segment], got {shown(pair)}")
        a, b = pair
        for s in (a, b):
            if s not in segments:
                raise _fail(name, where, f"unknown segment {s!r}")
        if a == b:
            raise _fail(name, where, f"pairs segment {a!r} with itself")
        if parent_of is not None and (parent_of.get(a) == b or parent_of.get(b) == a):
            raise _fail(name, where, f"{a!r} and {b!r} are adjacent links")
        key = frozenset((a, b))
        if key in seen:
            raise _fail(name, where, f"duplicate pair {a!r}-{b!r}")
        seen.add(key)
        pairs.append((a, b))

    obst = raw.get("obstacle_segments", [])
    if not isinstance(obst, list) or not all(isinstance(s, str) for s in obst):
        raise _fail(name, "obstacle_segments", "must be a list of segment names")
    for s in obst:
        if s not in segments:
            raise _fail(name, "obstacle_segments", f"unknown segment {s!r}")
    if len(set(obst)) != len(obst):
        raise _fail(name, "obstacle_segments", "lists a segment twice")

    raw_bbl = raw.get("bbl")
    if not isinstance(raw_bbl, dict):
        raise _fail(name, "bbl", "a [bbl] table {segment, points} is needed")
    if raw_bbl.get("segment") not in segments:
        raise _fail(name, "bbl.segment", f"unknown segment {raw_bbl.get('segment')!r}")
    bbl_pts = _finite_vec3_list(raw_bbl.get("points"), 2, name, "bbl.points")
    bbl_pts.setflags(write=False)

    return SSVModel(
        segments=segments,
        self_pairs=tuple(pairs),
        obstacle_segments=tuple(obst),
        bbl=BoundingLine(raw_bbl["segment"], bbl_pts),
        source=str(path),
    )
