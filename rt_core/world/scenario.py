"""Scenario files (TOML): the walk to perform and the real objects of the simulated world.

The format is a public contract (docs/contracts.md, "Scenario file", lists every key, its unit
and range). Values are bounded by what the group's channels carry (``MAX_*`` below), so that a
scenario that loads can also be published. Unknown keys and impossible values raise a
ScenarioError that lists every problem of the file (the first ``MAX_ERRORS``), each naming the
file and the key, e.g. ``exp1.toml: object 'box' size[2]: must be > 0, got -0.1``. Built-in
scenarios ship in ``rt_core/scenarios/``."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import tomllib

from rt_core import messages as msgs
from rt_core.config import ConfigError, load_config
from rt_core.config.typed import listed, plain_copy
from rt_core.model.ssv_model import shown, ssv_problems
from rt_core.world.objects import SIZE_LEN, SIZE_NAMES, ObjectError, RealObject

BUILTIN_DIR = Path(__file__).resolve().parents[1] / "scenarios"

#: characters of a scenario file: 10,000 objects of ~200 characters each, with room to spare
MAX_TEXT = 16 * 1024 * 1024

#: bounds of a scenario's values: what the group's channels carry (rt_core/messages/), so that
#: a scenario that loads can also be announced (lola.run_info, lola.start), walked (lola.walk_cmd)
#: and published (lola.world_objects); beyond them the launcher or perception would fail later
MAX_NAME_LEN = 256  #: characters of the name (run_info.scenario)
MAX_DURATION = 1.0e6  #: s, run length (start.duration)
MAX_STEPS = 10_000  #: steps of the walk (walk_cmd.steps)
MAX_ID_LEN = msgs.MAX_ID_LEN  #: characters of an object id
MAX_OBJECTS = msgs.MAX_OBJECTS  #: objects of one scenario (one world_objects snapshot)
MAX_PARTS = msgs.MAX_PARTS  #: hand-made SSV parts of one object
MAX_SIZE = 100.0  #: m, a size entry (world_object.size)
MAX_POSITION = msgs.MAX_COORD  #: m, |coordinate| of a position
MAX_SPEED = 100.0  #: m/s, |velocity component|
MAX_YAW = 100.0  #: rad, |yaw|
MAX_TIME = 1.0e10  #: s, appear_at and vanish_at (the obstacle service's listed items)

TOP_KEYS = {"name", "description", "duration", "walk", "object", "params", "plant"}
#: the simulator host's plant profiles (``simhost.plant``), the names a [plant] table may give
PLANT_PROFILES = ("ideal", "realistic", "harsh")
PLANT_KEYS = ("profile", "seed")
MAX_PLANT_SEED = 2**63 - 1  #: a seed fits a signed 64-bit integer (msgpack, MCAP metadata)
OBJECT_KEYS = {
    "id",
    "shape",
    "size",
    "position",
    "yaw",
    "appear_at",
    "vanish_at",
    "velocity",
    "ssv",
}


class ScenarioError(ValueError):
    """A scenario file is missing or malformed: ``errors`` holds every problem found, each naming
    the file and the key; the message lists the first ``MAX_ERRORS`` of them, one per line."""

    def __init__(self, message: str | list[str], source: str = "") -> None:
        self.errors = [message] if isinstance(message, str) else list(message)
        super().__init__(listed(self.errors, source or "scenario"))


class _Problems:
    """The problems of one document, collected so that all of them are reported at once."""

    def __init__(self, src: str) -> None:
        self.src = src
        self.lines: list[str] = []

    def add(self, where: str, msg: str) -> None:
        self.lines.append(f"{self.src}: {where}: {msg}")

    def raise_if_any(self) -> None:
        if self.lines:
            raise ScenarioError(self.lines, self.src)


@dataclass(frozen=True)
class WalkSpec:
    """The walking command of a scenario (SI units; angles in degrees as in the file)."""

    steps: int
    step_length: float
    step_time: float
    step_width: float = 0.22
    turn_per_step_deg: float = 0.0
    sideways_step: float = 0.0
    step_height: float = 0.05
    double_support: float = 0.2

    @property
    def walk_time(self) -> float:
        """steps x step_time (s)."""
        return self.steps * self.step_time

    def to_dict(self) -> dict[str, Any]:
        return {
            "steps": self.steps,
            "step_length": self.step_length,
            "step_time": self.step_time,
            "step_width": self.step_width,
            "turn_per_step_deg": self.turn_per_step_deg,
            "sideways_step": self.sideways_step,
            "step_height": self.step_height,
            "double_support": self.double_support,
        }


#: [walk] key -> (required, check(value) -> error text or None)
def _real(lo: float, hi: float, lo_open: bool = False, hi_open: bool = False):
    def check(v: object) -> str | None:
        if not _finite(v):
            return f"must be a finite number, got {shown(v)}"
        if v < lo or (lo_open and v == lo) or v > hi or (hi_open and v == hi):
            lb = "(" if lo_open else "["
            rb = ")" if hi_open else "]"
            return f"must be in {lb}{lo}, {hi}{rb}, got {shown(v)}"
        return None

    return check


def _steps(v: object) -> str | None:
    if isinstance(v, bool) or not isinstance(v, int):
        return f"must be an integer, got {shown(v)}"
    if v < 0:
        return f"must be >= 0, got {v}"
    if v > MAX_STEPS:
        return f"must be <= {MAX_STEPS}, got {shown(v)}"
    return None


WALK_KEYS: dict[str, tuple[bool, Any]] = {
    "steps": (True, _steps),
    "step_length": (True, _real(-1.0, 1.0)),
    "step_time": (True, _real(0.0, 10.0, lo_open=True)),
    "step_width": (False, _real(0.0, 1.0, lo_open=True)),
    "turn_per_step_deg": (False, _real(-90.0, 90.0)),
    "sideways_step": (False, _real(-0.5, 0.5)),
    "step_height": (False, _real(0.0, 0.5)),
    "double_support": (False, _real(0.0, 1.0, hi_open=True)),
}


@dataclass(frozen=True)
class PlantSpec:
    """A scenario's [plant] table: which plant profile the simulator host draws, with which seed."""

    profile: str = "realistic"
    seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {"profile": self.profile, "seed": self.seed}


def resolve_plant(
    scenario: Scenario, profile: str | None = None, seed: int | None = None
) -> PlantSpec:
    """The plant of a run: ``profile`` and ``seed`` where given (command-line flags), else the
    scenario's [plant] table, else ``PlantSpec()``: realistic with seed 0 (issue 14: runs meet
    sensor noise, model errors and latency unless they ask for the ideal plant)."""
    base = scenario.plant or PlantSpec()
    spec = PlantSpec(
        base.profile if profile is None else profile, base.seed if seed is None else seed
    )
    err = _plant_profile(spec.profile) or _plant_seed(spec.seed)
    if err:
        raise ScenarioError(f"{scenario.source}: plant: {err}")
    return spec


@dataclass(frozen=True)
class Scenario:
    """A loaded scenario: name, walk, real objects (ids unique) and where it came from."""

    name: str
    walk: WalkSpec
    objects: tuple[RealObject, ...] = ()
    description: str = ""
    duration: float | None = None
    source: str = "<memory>"
    #: the scenario's changes to the configuration (``[params]``, checked by rt_core.config)
    params: Mapping[str, Any] = field(default_factory=dict)
    plant: PlantSpec | None = None  # the [plant] table, if the file has one

    def object(self, object_id: str) -> RealObject:
        for o in self.objects:
            if o.id == object_id:
                return o
        raise KeyError(f"scenario {self.name!r} has no object {object_id!r}")

    def to_dict(self) -> dict[str, Any]:
        """The scenario as plain data in the file's own layout (msgpack/TOML-safe); parse_scenario
        reads it back to an equal scenario."""
        out: dict[str, Any] = {"name": self.name}
        if self.description:
            out["description"] = self.description
        if self.duration is not None:
            out["duration"] = self.duration
        out["walk"] = self.walk.to_dict()
        if self.objects:
            out["object"] = [o.to_dict() for o in self.objects]
        if self.params:
            out["params"] = plain_copy(self.params)
        if self.plant is not None:
            out["plant"] = self.plant.to_dict()
        return out


def _number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _finite(v: object) -> bool:
    """A number (not a bool) that is finite as a float.

    TOML integers have no size limit and ``math.isfinite(10**400)`` raises OverflowError: an
    integer beyond the float range counts as not finite.
    """
    if not _number(v):
        return False
    try:
        return math.isfinite(v)  # type: ignore[arg-type]
    except OverflowError:
        return False


def _vec(value: object, n: int, where: str, bound: float, errs: _Problems) -> list[float] | None:
    """``n`` finite numbers of magnitude at most ``bound``; None (and the problems) otherwise."""
    if not isinstance(value, list):
        errs.add(where, f"must be a list of {n} numbers, got {shown(value)}")
        return None
    if len(value) != n:
        errs.add(where, f"must have {n} entries, got {len(value)}")
        return None
    ok = True
    for i, c in enumerate(value):
        if not _finite(c):
            errs.add(f"{where}[{i}]", f"must be a finite number, got {shown(c)}")
            ok = False
        elif abs(c) > bound:  # type: ignore[arg-type]
            errs.add(f"{where}[{i}]", f"must be within +-{bound:g}, got {shown(c)}")
            ok = False
    return [float(c) for c in value] if ok else None


def _parse_walk(raw: object, errs: _Problems) -> WalkSpec | None:
    if not isinstance(raw, dict):
        errs.add("walk", "a [walk] table with steps, step_length and step_time is needed")
        return None
    n = len(errs.lines)
    for key in raw:
        if key not in WALK_KEYS:
            errs.add(f"walk.{key}", f"unknown key (known: {', '.join(WALK_KEYS)})")
    values: dict[str, Any] = {}
    for key, (required, check) in WALK_KEYS.items():
        if key not in raw:
            if required:
                errs.add(f"walk.{key}", "missing")
            continue
        err = check(raw[key])
        if err:
            errs.add(f"walk.{key}", err)
            continue
        values[key] = raw[key] if key == "steps" else float(raw[key])
    return WalkSpec(**values) if len(errs.lines) == n else None


def _plant_profile(v: object) -> str | None:
    if not isinstance(v, str) or v not in PLANT_PROFILES:
        return f"must be one of {', '.join(PLANT_PROFILES)}, got {shown(v)}"
    return None


def _plant_seed(v: object) -> str | None:
    if isinstance(v, bool) or not isinstance(v, int):
        return f"must be an integer, got {shown(v)}"
    if not 0 <= v <= MAX_PLANT_SEED:
        return f"must be in [0, 2^63 - 1], got {shown(v)}"
    return None


def _parse_plant(raw: object, errs: _Problems) -> PlantSpec | None:
    if not isinstance(raw, dict):
        errs.add("plant", f"must be a table (profile, seed), got {shown(raw)}")
        return None
    n = len(errs.lines)
    for key in raw:
        if key not in PLANT_KEYS:
            errs.add(f"plant.{key}", f"unknown key (known: {', '.join(PLANT_KEYS)})")
    for key, check in (("profile", _plant_profile), ("seed", _plant_seed)):
        if key in raw and (err := check(raw[key])):
            errs.add(f"plant.{key}", err)
    if len(errs.lines) > n:
        return None
    return PlantSpec(raw.get("profile", PlantSpec.profile), raw.get("seed", 0))


def parse_object(raw: object, src: str, index: int = 0) -> RealObject:
    """One [[object]] table (also the format of ``lola/world/objects`` messages) -> RealObject;
    ScenarioError listing every problem of the table."""
    errs = _Problems(src)
    obj = _object(raw, index, errs)
    errs.raise_if_any()
    assert obj is not None
    return obj


def _object(raw: object, index: int, errs: _Problems) -> RealObject | None:
    """The object of one [[object]] table, or None with its problems added to ``errs``."""
    if not isinstance(raw, dict):
        errs.add(f"object[{index}]", f"must be a table, got {shown(raw)}")
        return None
    oid = raw.get("id")
    if not isinstance(oid, str) or not oid:
        errs.add(f"object[{index}].id", f"must be a non-empty string, got {shown(oid)}")
        return None
    if len(oid) > MAX_ID_LEN:
        errs.add(f"object[{index}].id", f"at most {MAX_ID_LEN} characters, got {len(oid)}")
        return None
    n = len(errs.lines)
    where = f"object {oid!r}"
    for key in raw:
        if key not in OBJECT_KEYS:
            errs.add(f"{where} {key}", f"unknown key (known: {', '.join(sorted(OBJECT_KEYS))})")
    for key in ("shape", "size", "position"):
        if key not in raw:
            errs.add(f"{where} {key}", "missing")
    shape = raw.get("shape")
    size = None
    if "shape" not in raw:
        pass
    elif not isinstance(shape, str) or shape not in SIZE_LEN:  # a TOML array or table: unhashable
        errs.add(f"{where} shape", f"must be one of {', '.join(SIZE_LEN)}, got {shown(shape)}")
    elif "size" in raw:
        k = SIZE_LEN[shape]
        if isinstance(raw["size"], list) and len(raw["size"]) != k:
            errs.add(
                f"{where} size",
                f"a {shape} needs {k} entries ({', '.join(SIZE_NAMES[shape])}), "
                f"got {len(raw['size'])}",
            )
        else:
            size = _vec(raw["size"], k, f"{where} size", MAX_SIZE, errs)
            for i, v in enumerate(size or ()):
                if v <= 0.0:
                    errs.add(f"{where} size[{i}]", f"must be > 0, got {shown(v)}")
    position = (
        _vec(raw["position"], 3, f"{where} position", MAX_POSITION, errs)
        if "position" in raw
        else None
    )
    velocity = (
        _vec(raw["velocity"], 3, f"{where} velocity", MAX_SPEED, errs)
        if "velocity" in raw
        else [0.0, 0.0, 0.0]
    )
    scalars: dict[str, float] = {}
    for key, default in (("yaw", 0.0), ("appear_at", 0.0), ("vanish_at", math.inf)):
        if key not in raw:
            scalars[key] = default
            continue
        v = raw[key]
        bound = MAX_YAW if key == "yaw" else MAX_TIME
        if not _finite(v):
            errs.add(f"{where} {key}", f"must be a finite number, got {shown(v)}")
        elif abs(v) > bound:
            errs.add(f"{where} {key}", f"must be within +-{bound:g}, got {shown(v)}")
        else:
            scalars[key] = float(v)
    appear, vanish = scalars.get("appear_at"), scalars.get("vanish_at")
    if appear is not None and appear < 0.0:
        errs.add(f"{where} appear_at", f"must be >= 0, got {appear}")
    elif appear is not None and vanish is not None and vanish <= appear:
        errs.add(f"{where} vanish_at", f"must be later than appear_at = {appear}, got {vanish}")
    ssv = _object_ssv(raw["ssv"], where, errs) if "ssv" in raw else None
    if len(errs.lines) > n:
        return None
    assert size is not None and position is not None and velocity is not None
    try:
        return RealObject(oid, shape, tuple(size), position, velocity=velocity, ssv=ssv, **scalars)
    except ObjectError as exc:  # every check above should have caught it first
        errs.add(where, str(exc))
        return None


def _object_ssv(table: object, where: str, errs: _Problems) -> tuple | None:
    """An object's hand-made SSVs ([object.ssv] with its parts list), or None (problems added)."""
    if not isinstance(table, dict):
        errs.add(f"{where} ssv", "must be a table with a 'parts' list")
        return None
    for key in table:
        if key != "parts":
            errs.add(f"{where} ssv.{key}", "unknown key (known: parts)")
    parts = table.get("parts")
    if not isinstance(parts, list) or not parts:
        errs.add(
            f"{where} ssv.parts",
            f"must be a non-empty list of {{type, points, radius}}, got {shown(parts)}",
        )
        return None
    if len(parts) > MAX_PARTS:
        errs.add(f"{where} ssv.parts", f"at most {MAX_PARTS} parts, got {len(parts)}")
        return None
    out = [
        ssv_problems(p, errs.src, f"{where} ssv.parts[{j}]", errs.lines)
        for j, p in enumerate(parts)
    ]
    return tuple(out) if all(s is not None for s in out) else None


def parse_scenario(raw: Mapping[str, Any], src: str = "<memory>") -> Scenario:
    """Validate a scenario given as plain data (a parsed TOML file or ``Scenario.to_dict()``);
    ScenarioError listing every problem found."""
    if not isinstance(raw, Mapping):
        raise ScenarioError(f"{src}: a scenario must be a table, got {type(raw).__name__}", src)
    errs = _Problems(src)
    for key in raw:
        if key not in TOP_KEYS:
            errs.add(key, f"unknown key (known: {', '.join(sorted(TOP_KEYS))})")
    name = raw.get("name")
    if not isinstance(name, str) or not name.strip():
        errs.add("name", f"must be a non-empty string, got {shown(name)}")
    elif len(name) > MAX_NAME_LEN:
        errs.add("name", f"at most {MAX_NAME_LEN} characters, got {len(name)}")
    description = raw.get("description", "")
    if not isinstance(description, str):
        errs.add("description", f"must be a string, got {shown(description)}")
    duration = raw.get("duration")
    if duration is not None and (not _finite(duration) or not 0.0 < duration <= MAX_DURATION):
        errs.add(
            "duration",
            f"must be a finite number > 0 and <= {MAX_DURATION:g} (s), got {shown(duration)}",
        )
    walk = _parse_walk(raw.get("walk"), errs)
    params = _parse_params(raw.get("params", {}), errs)
    raw_objects = raw.get("object", [])
    objects: list[RealObject] = []
    if not isinstance(raw_objects, list):
        errs.add("object", "must be an array of tables ([[object]])")
    elif len(raw_objects) > MAX_OBJECTS:
        errs.add("object", f"at most {MAX_OBJECTS} objects, got {len(raw_objects)}")
    else:
        seen: set[str] = set()
        for i, ro in enumerate(raw_objects):
            obj = _object(ro, i, errs)
            if obj is None:
                continue
            if obj.id in seen:
                errs.add(f"object {obj.id!r} id", "duplicate id")
            seen.add(obj.id)
            objects.append(obj)
    plant = _parse_plant(raw["plant"], errs) if "plant" in raw else None
    errs.raise_if_any()
    assert walk is not None
    return Scenario(
        name=name,
        walk=walk,
        objects=tuple(objects),
        description=description,
        duration=None if duration is None else float(duration),
        source=src,
        params=params,
        plant=plant,
    )


def _parse_params(raw: Any, errs: _Problems) -> dict[str, Any]:
    """The ``[params]`` table: a partial configuration, checked against the whole tree (every
    problem named with its key) so that a scenario with a bad parameter never starts a run."""
    if not isinstance(raw, Mapping):
        errs.add("params", "must be a table ([params])")
        return {}
    if not raw:
        return {}
    try:
        load_config(raw)
    except ConfigError as exc:
        errs.lines += [f"{errs.src}: params.{e}" for e in exc.errors]
        return {}
    return plain_copy(raw)


def builtin_names() -> list[str]:
    """Names of the scenarios shipped with the package."""
    return sorted(p.stem for p in BUILTIN_DIR.glob("*.toml"))


def resolve_scenario_path(path_or_name: str | Path) -> Path:
    """A built-in name (``builtin_names``: ``flat``, ``exp1``, ...) or a path -> the file's path."""
    s = str(path_or_name)
    p = Path(s)
    if isinstance(path_or_name, Path) or p.suffix == ".toml" or "/" in s or p.exists():
        return p
    builtin = BUILTIN_DIR / f"{s}.toml"
    if builtin.is_file():
        return builtin
    raise ScenarioError(
        f"{s}: no such scenario file, and not a built-in "
        f"scenario (built-ins: {', '.join(builtin_names())})"
    )


def load_scenario(path_or_name: str | Path) -> Scenario:
    """Load and validate a scenario file, or a built-in scenario by name."""
    path = resolve_scenario_path(path_or_name)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read the scenario file: {exc}") from None
    scenario = loads_scenario(text, path.name)
    return replace(scenario, source=str(path))


def loads_scenario(text: str, src: str = "<text>") -> Scenario:
    """Load and validate a scenario from its TOML text; errors name ``src`` (a file name) and the
    key.

    The one path from text to Scenario: ``load_scenario`` reads a file through it, and the
    fuzzer (``lola fuzz --channel scenario``) feeds it what a person might have typed.
    """
    if not isinstance(text, str):
        raise ScenarioError(f"{src}: a scenario is TOML text, got {type(text).__name__}")
    if len(text) > MAX_TEXT:
        raise ScenarioError(
            f"{src}: {len(text)} characters; a scenario file has at most {MAX_TEXT}"
        )
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{src}: not valid TOML: {exc}") from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise ScenarioError(f"{src}: not valid TOML: arrays or tables nested too deeply") from None
    except (
        ValueError
    ) as exc:  # int(): an integer of more than 4,300 digits (sys.get_int_max_str_digits)
        raise ScenarioError(f"{src}: not valid TOML: {shown(str(exc))}") from None
    return parse_scenario(raw, src)
