"""Reconstruction case files (YAML, schema 1.0): load, validate, resolve.

A *case file* says what is known about one collision: the vehicles (mass,
inertia, heading, impact centre), which pre-impact speeds are known and
which are to be reconstructed, the prior group and bounds of the collision
parameters (e, mu/mu0, Γ), the evidence with its accuracy, and the sampler
settings. ``docs/case-files.md`` documents every key; ``cases/`` holds
commented examples.

* :func:`load_case` reads and validates a file and returns a :class:`Case`,
  SI inside (m, kg, s, rad);
* :func:`resolve` gives the case with every default filled in, as plain
  data (SI value and unit of each quantity) to save beside results;
* :func:`case_hash` is the sha256 of the file's bytes, for provenance.

Validation runs twice, as pyhf and cabinetry do, and all problems of both
stages are raised together as one :class:`~bayes_sideswipe.errors.RecordError`:

1. *schema*: the JSON Schema ``schemas/case-1.2.json`` shipped in the
   package (unknown keys refused with the closest known ones, required keys,
   types), plus the alternatives JSON Schema would state only with unreadable
   ``oneOf`` errors (one way of giving the yaw inertia; a speed either
   ``known`` or ``unknown``);
2. *meaning*: units of the right dimension, values in range, unique vehicle
   names, evidence naming an existing vehicle, configuration and prior group
   consistent, at least one unknown speed and one piece of evidence.

Every line of the error reads ``<file>: <key path>: <what was wrong>; expected
<what>``. Key paths count list items from 0: ``vehicles[1].impact_centre.d``.
A key with a schema problem is not checked again in the meaning stage.

Units: a quantity is a string with a unit (``"109.4 km/h"``) or a bare number,
read in SI. Angles and yaw rates must carry a unit (a bare ``180`` is
refused): degrees and radians are too easily confused.

Frames (see :mod:`bayes_sideswipe.pim`): headings, departure angles and the
impact-centre angles ``phi`` are as in the PIM module. The Γ bounds are in the
*test frame* of the IIHS tests, from vehicle 1's heading toward its engaged
side, so that the priors learnt from the tests apply to any case;
:func:`gamma_to_global` maps them to the global Γ of :mod:`~bayes_sideswipe.pim`.

This module imports neither JAX nor NumPyro, so the CLI can validate a case
before paying for them.
"""

import difflib
import hashlib
import json
import math
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

from ._schema import load_versioned_schema
from .errors import InputError, RecordError
from .units import DEG, KMH, SI_UNITS, registry, to_si

CASE_SCHEMA_VERSION = "1.2"
"""Version of the case-file schema implemented here."""

_SCHEMA_FILE = f"case-{CASE_SCHEMA_VERSION}.json"

PRIOR_GROUPS = {
    "barrier": ("barrier_sideswipe", "barrier_non_sideswipe", "barrier_any"),
    "vehicle": ("vehicle_sideswipe", "vehicle_non_sideswipe", "vehicle_any"),
}
"""Prior groups allowed for each configuration."""

VEHICLE_COUNT = {"barrier": 1, "vehicle": 2}
CHAIN_METHODS = ("sequential", "parallel", "vectorized")

DEFAULT_SPEED_PRIOR = (0.0, 250 * KMH)
"""Uniform prior of an unknown pre-impact speed when the file gives none, m/s."""
DEFAULT_E_BOUNDS = (0.0, 1.0)
DEFAULT_MU_FRAC_BOUNDS = (0.05, 1.0)
DEFAULT_GAMMA_BOUNDS = (0.0, math.pi / 2)

# Physical range of each bound: (low, low is allowed, high, high is allowed).
_BOUND_RANGES = {
    "e": (0.0, True, 1.0, True),
    "mu_frac": (0.0, False, 1.0, True),
    "gamma": (0.0, True, math.pi / 2, True),
}

SIGMA_FROM_FILE = "case file"


@dataclass(frozen=True)
class EvidenceKind:
    """What one kind of evidence measures, and its default accuracy."""

    quantity: str  # physical kind of value and sigma (a key of units.SI_UNITS)
    meaning: str
    nonnegative: bool  # a magnitude: the value must be >= 0
    default_sigma: float | None = None  # absolute default, SI
    default_sigma_relative: float | None = None  # default as a fraction of |value|
    sigma_source: str | None = None  # the documented default and its citation; None: sigma required
    items: tuple = ()  # a scene point: the two model items (x, y) one file entry becomes


_EDR_DELTA_V = (
    "default 10 % of |value|: EDR delta-V accuracy +/-10 % (49 CFR 563.8, Table III), "
    "taken as one standard deviation (conservative: the regulation bounds the error)"
)

EVIDENCE_KINDS = {
    "speed": EvidenceKind(
        "speed", "pre-impact CG speed (EDR 'speed, vehicle indicated')", True, default_sigma=1 * KMH,
        sigma_source="default 1 km/h: EDR 'speed, vehicle indicated' accuracy +/-1 km/h (49 CFR 563.8, "
                     "Table III), taken as one standard deviation (conservative: the regulation bounds the error)",
    ),
    "delta_v_long": EvidenceKind(
        "speed", "change of CG velocity along the pre-impact heading (EDR longitudinal delta-V; "
                 "a frontal deceleration is negative)", False,
        default_sigma_relative=0.10, sigma_source=_EDR_DELTA_V,
    ),
    "delta_v_lat": EvidenceKind(
        "speed", "change of CG velocity to the vehicle's pre-impact left (EDR lateral delta-V)", False,
        default_sigma_relative=0.10, sigma_source=_EDR_DELTA_V,
    ),
    "delta_v": EvidenceKind(
        "speed", "magnitude of the change of CG velocity", True,
        default_sigma_relative=0.10, sigma_source=_EDR_DELTA_V,
    ),
    "departure_angle": EvidenceKind(
        "angle", "direction of the post-impact CG velocity, global frame (e.g. from tire marks)", False,
        default_sigma=3 * DEG,
        sigma_source="default 3 deg: bayes-sideswipe's default accuracy of a CG departure direction measured "
                     "from tire marks at the scene (a typical scene-measurement accuracy; this project's "
                     "default, not a regulation)",
    ),
    "post_speed": EvidenceKind("speed", "post-impact CG speed", True),
    "yaw_rate": EvidenceKind("yaw_rate", "post-impact yaw rate, counter-clockwise positive", False),
    # Scene evidence (schema 1.2): the post-impact trajectory to rest (bayes_sideswipe.trajectory).
    "rest_position": EvidenceKind(
        "length", "CG position at rest, {x, y} in the scene frame (global axes, origin at the point of impact "
                  "unless scene.impact_point says otherwise)", False, default_sigma=0.5,
        sigma_source="default 0.5 m per coordinate: this project's default for a rest position of the CG "
                     "located from a scene survey of the tire positions (the CG itself is not marked); not a "
                     "published standard",
        items=("rest_x", "rest_y"),
    ),
    "rest_heading": EvidenceKind(
        "angle", "heading at rest, global frame (compared on the circle)", False, default_sigma=5 * DEG,
        sigma_source="default 5 deg: this project's default for a heading at rest from a scene survey; not a "
                     "published standard",
    ),
    "path_point": EvidenceKind(
        "length", "a point {x, y} on the post-impact path of the CG, or of one tire (key wheel) for a tire "
                  "mark, scene frame; the model compares it with the nearest point of that path", False,
        default_sigma=0.3,
        sigma_source="default 0.3 m per coordinate: this project's default for a surveyed point of a tire "
                     "mark or gouge; not a published standard",
        items=("path_x", "path_y"),
    ),
    "travel_distance": EvidenceKind(
        "length", "length of the CG path from separation to rest", True, default_sigma_relative=0.10,
        sigma_source="default 10 % of |value|: this project's default (the separation point is rarely known "
                     "to better than a car length); not a published standard",
    ),
}
"""The evidence kinds of a case file, in the order of the schema's enum."""

_SCENE_FILE_KINDS = ("rest_position", "rest_heading", "path_point", "travel_distance")

SCENE_KINDS = ("rest_x", "rest_y", "rest_heading", "path_x", "path_y", "travel_distance")
"""Model items computed from the post-impact trajectory (:mod:`bayes_sideswipe.trajectory`)."""


def evidence_kind(item_kind):
    """The :class:`EvidenceKind` of a model item kind (``rest_x`` belongs to ``rest_position``)."""
    for name, spec in EVIDENCE_KINDS.items():
        if item_kind == name or item_kind in spec.items:
            return spec
    raise KeyError(item_kind)


# --------------------------------------------------------------------------
# the case, SI inside


@dataclass(frozen=True)
class SpeedSpec:
    """Pre-impact CG speed of one vehicle."""

    known: float | None  # m/s if fixed; None = unknown, sampled
    prior_low: float  # m/s, uniform prior bounds when unknown (both = known when known)
    prior_high: float


@dataclass(frozen=True)
class VehicleSpec:
    """One vehicle, SI units, global frame (:mod:`bayes_sideswipe.pim`)."""

    name: str
    mass: float  # kg
    inertia: float  # kg m^2: given, radius_of_gyration**2 * mass, or I_curb / m_curb * m (Eq. 2)
    heading: float  # rad, global frame, in (-pi, pi]
    d: float  # m, CG to impact centre
    phi: float  # rad, from the heading, counter-clockwise; > 0 = impact on the vehicle's left
    speed: SpeedSpec
    travel_angle: float = 0.0  # rad, direction of the CG velocity relative to the heading (sideslip)
    assumptions: str = ""  # free text: where the data come from, what was assumed
    inertia_source: str = ""  # how the inertia was obtained, e.g. "radius_of_gyration 1.65 m: k^2 m"
    uncertainty: tuple = ()  # ((input, sd), ...), SI; inputs of inference.UNCERTAIN_INPUTS (schema 1.2)
    post_impact: "PostImpactSpec | None" = None  # separation to rest (scene evidence), schema 1.2


@dataclass(frozen=True)
class PostImpactSpec:
    """How a vehicle moves from separation to rest (:mod:`bayes_sideswipe.trajectory`), SI."""

    surface: str  # a key of trajectory.SURFACES
    friction: tuple  # (low, high): uniform prior of the drag factor of a locked tire
    friction_source: str
    rolling_resistance: float
    front: float  # m, CG to front axle
    rear: float  # m, CG to rear axle
    track: float  # m
    wheels: tuple  # per trajectory.WHEELS: (state, brake fraction b, steer angle rad)


@dataclass(frozen=True)
class CollisionSpec:
    """Prior and hard bounds of the collision parameters."""

    prior_group: str  # a value of PRIOR_GROUPS; "_any" = mixture, the reconstruction reports P(sideswipe)
    priors_file: str | None = None  # absolute path of a prior file; None = the package default
    priors_version: int | None = None  # pinned version; None = latest
    e_bounds: tuple[float, float] = DEFAULT_E_BOUNDS
    mu_frac_bounds: tuple[float, float] = DEFAULT_MU_FRAC_BOUNDS
    gamma_bounds: tuple[float, float] = DEFAULT_GAMMA_BOUNDS  # rad, *test frame* (gamma_to_global)
    effects: tuple = ()  # EffectSpec, in the order they compose
    discrepancy: str = "priors"  # "priors": the prior file's model discrepancy, if it has one; "none": PIM exact


@dataclass(frozen=True)
class EffectSpec:
    """A physical effect added to PIM (bayes_sideswipe.effects) and how its parameters are set."""

    effect: str  # built-in name, or absolute path of a .py effect file
    fixed: tuple = ()  # ((name, value), ...), SI
    normal: tuple = ()  # ((name, mean, sd), ...): Normal prior truncated to the parameter's bounds


@dataclass(frozen=True)
class Evidence:
    """One measurement the reconstruction must match (SI)."""

    kind: str  # a key of EVIDENCE_KINDS, or one of its items (rest_x, rest_y, path_x, path_y)
    vehicle: int  # index into Case.vehicles (the file names the vehicle)
    value: float
    sigma: float  # one standard deviation
    sigma_source: str  # "case file", or the documented default with its citation
    source: str = ""  # free text ("EDR", "tire marks", "video")
    point: tuple = ()  # path_x / path_y: the surveyed point (x, y), m, scene frame
    wheel: str = ""  # path_x / path_y: the tire whose track it is on; "" = the CG path


@dataclass(frozen=True)
class SamplerSpec:
    """MCMC settings (NUTS in NumPyro)."""

    chains: int = 4
    warmup: int = 1000
    draws: int = 1000
    seed: int = 0
    chain_method: str = "vectorized"  # sequential | parallel | vectorized
    target_accept: float = 0.9


@dataclass(frozen=True)
class Case:
    """A validated reconstruction case."""

    path: str
    sha256: str  # of the file's bytes
    name: str
    description: str
    configuration: str  # "barrier" | "vehicle"
    vehicles: tuple[VehicleSpec, ...]  # 1 for barrier, 2 for vehicle
    collision: CollisionSpec
    evidence: tuple[Evidence, ...]
    sampler: SamplerSpec
    impact_point: tuple = (0.0, 0.0)  # m: the point of impact in the scene frame (scene.impact_point)


def gamma_to_global(case, gamma_test):
    """Γ of the test frame to Γ of the global frame: ``heading_1 + sign(phi_1) * gamma_test``.

    The test frame is that of the IIHS tests (Fig. A-1, Eq. A5): Γ measured
    from vehicle 1's heading toward the side it is struck on. Works on floats
    and on arrays (NumPy or JAX) alike.
    """
    v1 = case.vehicles[0]
    return v1.heading + math.copysign(1.0, v1.phi) * gamma_test


# --------------------------------------------------------------------------
# public API


def case_hash(path):
    """sha256 (hex) of the bytes of the file at ``path``."""
    path = Path(path)
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as exc:
        raise RecordError(f"{path}: cannot read the case file ({exc.strerror or exc}); expected a readable file") from None


def load_case(path):
    """Read a case file, validate it (schema, then meaning) and return a :class:`Case`.

    Raises :class:`RecordError` listing every problem found; each line names
    the file, the key path and what was expected.
    """
    path = Path(path)
    source = str(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise RecordError(
            f"{source}: cannot read the case file ({exc.strerror or exc}); expected an existing, readable YAML file"
        ) from None
    data = _parse_yaml(raw, source)
    checker = _Checker(source, path.parent)
    checker.schema_stage(data)
    case = checker.meaning_stage(data, path=source, sha256=hashlib.sha256(raw).hexdigest(), stem=path.stem)
    checker.raise_if_problems()
    return case


def resolve(case):
    """The case as plain data, every default filled in: ready for ``yaml.safe_dump``.

    Each quantity is ``{value: <SI number>, unit: <SI unit>}``; defaults are
    written out, and each evidence item says where its sigma came from.
    """
    from . import __version__

    def q(value, kind):
        return {"value": float(value), "unit": SI_UNITS[kind]}

    def bounds(pair, kind):
        return {"low": float(pair[0]), "high": float(pair[1]), "unit": SI_UNITS[kind]}

    vehicles = []
    for v in case.vehicles:
        if v.speed.known is not None:
            speed = {"known": q(v.speed.known, "speed")}
        else:
            speed = {"unknown": True, "prior": {"low": q(v.speed.prior_low, "speed"), "high": q(v.speed.prior_high, "speed")}}
        vehicles.append({
            "name": v.name,
            "mass": q(v.mass, "mass"),
            "inertia": q(v.inertia, "inertia"),
            "inertia_source": v.inertia_source,
            "heading": q(v.heading, "angle"),
            "impact_centre": {"d": q(v.d, "length"), "phi": q(v.phi, "angle")},
            "speed": speed,
            "travel_angle": q(v.travel_angle, "angle"),
            "uncertainty": {n: q(sd, _Checker._UNCERTAIN_KINDS[n]) for n, sd in v.uncertainty},
            "assumptions": v.assumptions,
            **({"post_impact": _resolve_post_impact(v.post_impact, q)} if v.post_impact else {}),
        })
    c = case.collision
    gamma_global = sorted(float(gamma_to_global(case, g)) for g in c.gamma_bounds)
    return {
        "schema_version": CASE_SCHEMA_VERSION,
        "provenance": {
            "case_file": case.path,
            "sha256": case.sha256,
            "schema": f"case-{CASE_SCHEMA_VERSION}",
            "package_version": __version__,
        },
        "name": case.name,
        "description": case.description,
        "configuration": case.configuration,
        "vehicles": vehicles,
        "collision": {
            "prior_group": c.prior_group,
            "priors": {"file": c.priors_file, "version": c.priors_version},
            "discrepancy": c.discrepancy,
            "effects": [{"effect": x.effect,
                         "params": [{"name": n, "value": v} for n, v in x.fixed]
                         + [{"name": n, "mean": m, "sd": sd} for n, m, sd in x.normal]} for x in c.effects],
            "bounds": {
                "e": bounds(c.e_bounds, "dimensionless"),
                "mu_frac": bounds(c.mu_frac_bounds, "dimensionless"),
                "gamma": {**bounds(c.gamma_bounds, "angle"),
                          "frame": "test: from vehicle 1's heading toward its engaged side"},
                "gamma_global": {"low": gamma_global[0], "high": gamma_global[1], "unit": "rad",
                                 "frame": "global: heading_1 + sign(phi_1) * gamma (bayes_sideswipe.pim)"},
            },
        },
        "evidence": [
            {
                "kind": e.kind,
                "vehicle": case.vehicles[e.vehicle].name,
                "vehicle_index": e.vehicle,
                "value": q(e.value, evidence_kind(e.kind).quantity),
                "sigma": q(e.sigma, evidence_kind(e.kind).quantity),
                "sigma_source": e.sigma_source,
                "source": e.source,
                **({"point": {"x": q(e.point[0], "length"), "y": q(e.point[1], "length")},
                    "wheel": e.wheel or "CG"} if e.point else {}),
            }
            for e in case.evidence
        ],
        "scene": {"impact_point": {"x": q(case.impact_point[0], "length"), "y": q(case.impact_point[1], "length")}},
        "sampler": asdict(case.sampler),
    }


def _resolve_post_impact(p, q):
    from .surfaces import WHEELS

    return {"surface": p.surface,
            "friction": {"low": p.friction[0], "high": p.friction[1], "unit": "", "prior": "uniform",
                         "source": p.friction_source},
            "rolling_resistance": p.rolling_resistance,
            "axles": {"front": q(p.front, "length"), "rear": q(p.rear, "length"), "track": q(p.track, "length")},
            "wheels": {w: {"state": st, "brake": b, "steer": q(d, "angle")} for w, (st, b, d) in zip(WHEELS, p.wheels)}}


def schema():
    """A copy of the case-file schema (a JSON Schema dict)."""
    return json.loads(json.dumps(_schema()[0]))


# --------------------------------------------------------------------------
# reading


@lru_cache(maxsize=1)
def _schema():
    """The shipped schema, itself checked to be valid JSON Schema (2020-12) and to match this module."""
    spec, validator = load_versioned_schema(_SCHEMA_FILE, CASE_SCHEMA_VERSION, "case.py")
    defs = spec["$defs"]
    # The schema and this module list the same choices: a guard against editing only one of them.
    for listed, here in (
        (defs["evidence"]["properties"]["kind"]["enum"], list(EVIDENCE_KINDS)),
        (sorted(defs["collision"]["properties"]["prior_group"]["enum"]), sorted(g for gs in PRIOR_GROUPS.values() for g in gs)),
        (defs["sampler"]["properties"]["chain_method"]["enum"], list(CHAIN_METHODS)),
        (spec["properties"]["configuration"]["enum"], list(VEHICLE_COUNT)),
    ):
        if listed != here:
            raise RuntimeError(f"{_SCHEMA_FILE} lists {listed}, case.py {here}")
    return spec, validator


def _parse_yaml(raw, source):
    import yaml

    class Loader(yaml.SafeLoader):
        """SafeLoader that refuses a key given twice (PyYAML silently keeps the last)."""

    def mapping(loader, node, deep=False):
        loader.flatten_mapping(node)
        seen = {}
        for key_node, _ in node.value:
            key = loader.construct_object(key_node, deep=deep)
            try:
                first = seen.setdefault(key, key_node.start_mark.line + 1)
            except TypeError:
                raise yaml.constructor.ConstructorError(
                    None, None, f"a key must be a plain value, got {key!r}", key_node.start_mark) from None
            if first != key_node.start_mark.line + 1:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} is given twice (first on line {first})", key_node.start_mark)
        return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)

    Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, mapping)
    try:
        text = raw.decode("utf-8-sig")
        data = yaml.load(text, Loader=Loader)  # noqa: S506 (a SafeLoader subclass)
    except UnicodeDecodeError as exc:
        raise RecordError(f"{source}: not UTF-8 text ({exc}); expected a YAML file in UTF-8") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "(file)"
        problem = getattr(exc, "problem", None) or str(exc)
        raise RecordError(f"{source}: {where}: invalid YAML: {problem}; expected a valid YAML mapping "
                          "(see docs/case-files.md)") from None
    if data is None:
        raise RecordError(f"{source}: (top level): the file is empty; expected a YAML mapping with at least "
                          "schema_version, configuration, vehicles, collision and evidence")
    return data


# --------------------------------------------------------------------------
# quantities

_ANGLE_KINDS = ("angle", "yaw_rate")
_KIND_TEXT = {  # kind: (article + name, example)
    "speed": ("a speed", "109.4 km/h"),
    "length": ("a length", "1.83 m"),
    "mass": ("a mass", "2400 kg"),
    "inertia": ("a yaw moment of inertia", "3166.3 kg*m^2"),
    "angle": ("an angle", "167.4 deg"),
    "yaw_rate": ("a yaw rate", "102.75 deg/s"),
    "dimensionless": ("a fraction", "5 %"),
}


def _expected(kind):
    """'a speed such as '109.4 km/h' (a bare number is read in m/s)'."""
    name, example = _KIND_TEXT[kind]
    if kind in _ANGLE_KINDS:
        return f"{name} with its unit, such as '{example}' (bare numbers are refused: degrees and radians are too easily confused)"
    if kind == "dimensionless":
        return "a fraction such as 0.05 or a percentage such as '5 %'"
    return f"{name} such as '{example}' (a bare number is read in {SI_UNITS[kind]})"


class _Bad(ValueError):
    """A quantity that cannot be read; the message says what was got."""


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _number_text(text):
    try:
        return float(text)
    except ValueError:
        return None


def _what_is(quantity):
    """'a mass', 'an angle': what a parsed pint quantity is, for messages."""
    ureg = registry()
    root = str(ureg.get_root_units(quantity.units)[1])
    if "radian" in root:
        return "a yaw rate" if "second" in root else ("an angle" if root == "radian" else f"a quantity in {root}")
    for kind, (name, _) in _KIND_TEXT.items():
        if kind not in _ANGLE_KINDS and quantity.dimensionality == ureg.Quantity(1, SI_UNITS[kind] or "").dimensionality:
            return "a pure number" if kind == "dimensionless" else name
    return f"a quantity of dimension {quantity.dimensionality}"


def _to_si(value, kind):
    """One quantity to SI, or :class:`_Bad` saying what was got.

    pint treats the radian as dimensionless, so on its own it would read
    ``e: "5 deg"`` or a yaw rate ``"3 Hz"``; angle kinds must therefore
    contain an angle unit and the other kinds must not.
    """
    if isinstance(value, str):
        text = value.strip()
        bare = _number_text(text)
    elif _is_number(value):
        text, bare = None, float(value)
    else:
        raise _Bad(f"got {value!r}")
    if bare is not None:
        if kind in _ANGLE_KINDS:
            raise _Bad(f"got the bare number {value!r}")
        si = bare
    else:
        if "," in text:
            # pint drops the comma: "109,4 km/h" would silently be 1094 km/h.
            raise _Bad(f"got {value!r}, which contains a comma")
        ureg = registry()
        try:
            quantity = ureg.Quantity(text)
        except Exception:  # pint raises several types for unreadable text
            raise _Bad(f"got {value!r}, which is not a number with a unit") from None
        _check_prefixes(ureg, quantity, value)
        has_angle = "radian" in str(ureg.get_root_units(quantity.units)[1])
        if quantity.unitless and kind != "dimensionless":
            raise _Bad(f"got {value!r}, which is a pure number (no physical unit)")
        if has_angle != (kind in _ANGLE_KINDS):
            raise _Bad(f"got {value!r}, which is {_what_is(quantity)}")
        try:
            si = to_si(text, kind)
        except RecordError:
            raise _Bad(f"got {value!r}, which is {_what_is(quantity)}") from None
    if not math.isfinite(si):
        raise _Bad(f"got {value!r}, which is not finite")
    return si


# Units that may carry an SI prefix (km, mm, kg, ms, mrad, kN). pint would
# also prefix any other unit, so that "kmph" reads as kilo-mph, 1000 mph.
_PREFIXABLE = frozenset({"meter", "gram", "second", "radian", "newton"})


def _check_prefixes(ureg, quantity, value):
    for name, _ in quantity.unit_items():
        for prefix, unit, _suffix in ureg.parse_unit_name(name):
            if prefix and unit not in _PREFIXABLE:
                raise _Bad(f"got {value!r}, which pint reads as {prefix}-{unit.replace('_', ' ')} "
                           f"(an SI prefix on a non-metric unit)")


def _wrap(angle):
    """An angle in (-pi, pi]."""
    wrapped = math.remainder(angle, 2 * math.pi)
    return math.pi if wrapped <= -math.pi else wrapped


def _fmt(value, kind):
    """A SI value for messages, with degrees beside radians."""
    if kind == "angle":
        return f"{value / DEG:.6g} deg"
    if kind == "yaw_rate":
        return f"{value / DEG:.6g} deg/s"
    if kind == "speed":
        return f"{value:.6g} m/s = {value / KMH:.6g} km/h"
    unit = SI_UNITS[kind]
    return f"{value:.6g}" + (f" {unit}" if unit else "")


# --------------------------------------------------------------------------
# the two stages


def _path(parts):
    out = ""
    for part in parts:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def _close(name, known):
    if not isinstance(name, str):
        return []
    lower = name.lower()
    prefix = [k for k in known if lower and (k.startswith(lower) or lower.startswith(k))]
    similar = difflib.get_close_matches(lower, known, n=3, cutoff=0.6)
    return list(dict.fromkeys(prefix + similar))[:3]


def _quote_list(items):
    items = [repr(i) for i in items]
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " or " + items[-1]


_TYPE_TEXT = {
    "object": "a mapping (key: value)",
    "array": "a list",
    "string": "a string",
    "integer": "an integer",
    "number": "a number",
    "boolean": "true or false",
}


def _type_name(value):
    if value is None:
        return "nothing (null)"
    return {dict: "a mapping", list: "a list", str: "a string", bool: "a boolean", int: "an integer",
            float: "a number"}.get(type(value), type(value).__name__)


@dataclass(frozen=True)
class _Problem:
    stage: str  # "schema" or "meaning"
    path: str  # key path, e.g. "vehicles[1].impact_centre.d"
    what: str  # what was wrong
    expected: str  # what was expected


class _Checker:
    """Collects the problems of both stages for one file."""

    def __init__(self, source, folder):
        self.source = source
        self.folder = folder
        self.problems = []
        self._schema_paths = set()
        self._positions = {}

    # -- bookkeeping

    def add(self, stage, path, what, expected):
        if stage == "meaning" and any(path == p or path.startswith((p + ".", p + "[")) for p in self._schema_paths):
            return  # already reported by the schema stage
        if stage == "schema":
            self._schema_paths.add(path)
        problem = _Problem(stage, path, what, expected)
        if problem not in self.problems:
            self.problems.append(problem)

    def raise_if_problems(self):
        if not self.problems:
            return
        order = {"schema": 0, "meaning": 1}
        position = self._positions

        def in_file(path):  # a missing key sorts with its parent
            while path not in position and path:
                path = path.rsplit(".", 1)[0] if "." in path else ("" if "[" not in path else path.rsplit("[", 1)[0])
            return position.get(path, 0)

        problems = sorted(self.problems, key=lambda p: (order[p.stage], in_file(p.path)))  # file order in a stage
        lines = [f"  - {self.source}: {p.path}: {p.what}; expected {p.expected} [{p.stage}]" for p in problems]
        n = len(problems)
        error = RecordError(
            f"{self.source}: {n} problem{'s' if n != 1 else ''} in case file "
            f"(schema case-{CASE_SCHEMA_VERSION}, see docs/case-files.md):\n" + "\n".join(lines)
        )
        error.problems = tuple((p.stage, p.path, p.what, p.expected) for p in problems)
        raise error

    # -- stage 1: schema

    def schema_stage(self, data):
        spec, validator = _schema()
        self._positions = _positions(data)
        for error in validator.iter_errors(data):
            self._schema_error(error, spec)
        if isinstance(data, dict):
            for i, vehicle in enumerate(_list(data.get("vehicles"))):
                if isinstance(vehicle, dict):
                    self._inertia_keys(vehicle, f"vehicles[{i}]")
                    if isinstance(vehicle.get("speed"), dict):
                        self._speed_keys(vehicle["speed"], f"vehicles[{i}].speed")

    def _schema_error(self, error, spec):
        parts = list(error.absolute_path)
        where = _path(parts)
        sub = error.schema if isinstance(error.schema, dict) else {}
        value = error.instance
        kind = error.validator
        if kind == "additionalProperties":
            known = list(sub.get("properties", {}))
            for key in value:
                if key not in known:
                    close = _close(key, known)
                    hint = f" (did you mean {_quote_list(close)}?)" if close else ""
                    path = _path(parts + [key]) if isinstance(key, str) else f"{_path(parts)}.{key!r}"
                    self.add("schema", path, f"unknown key {key!r}{hint}",
                             f"one of the keys {', '.join(known)} here")
        elif kind == "required":
            for key in error.validator_value:
                if key not in value:
                    self.add("schema", _path(parts + [key]), f"missing required key {key!r}",
                             self._describe(sub.get("properties", {}).get(key, {}), spec))
        elif kind == "type":
            x_kind = sub.get("x-kind")
            if x_kind:
                shown = f"the bare number {value!r}" if _is_number(value) and x_kind in _ANGLE_KINDS else f"{value!r} ({_type_name(value)})"
                self.add("schema", where, f"got {shown}", _expected(x_kind))
            else:
                types = error.validator_value if isinstance(error.validator_value, list) else [error.validator_value]
                self.add("schema", where, f"got {value!r} ({_type_name(value)})",
                         " or ".join(_TYPE_TEXT.get(t, t) for t in types))
        elif kind == "enum":
            close = _close(value, [str(v) for v in error.validator_value]) if parts != ["schema_version"] else []
            hint = f" (did you mean {_quote_list(close)}?)" if close and value not in close else ""
            self.add("schema", where, f"got {value!r}{hint}", f"one of {', '.join(map(repr, error.validator_value))}")
        elif kind in ("minItems", "maxItems"):
            if parts and parts[-1] in ("e", "mu_frac", "gamma"):
                self.add("schema", where, f"got a list of {len(value)} item{'s' if len(value) != 1 else ''}",
                         "a list of two values, [low, high]")
            else:
                self.add("schema", where, "got an empty list", "at least one vehicle")  # the only other minItems
        elif kind == "minLength":
            self.add("schema", where, f"got {value!r}", "a non-empty string")
        elif kind in ("minimum", "exclusiveMinimum", "maximum", "exclusiveMaximum"):
            op = {"minimum": ">=", "exclusiveMinimum": ">", "maximum": "<=", "exclusiveMaximum": "<"}[kind]
            self.add("meaning", where, f"got {value!r}", f"{parts[-1]} {op} {error.validator_value}")
        else:  # not reached by schema 1.0; kept so that no error is ever lost
            self.add("schema", where, error.message, f"what the schema case-{CASE_SCHEMA_VERSION} allows")

    @staticmethod
    def _describe(prop, spec):
        """What a missing key is, from its schema description (and its kind, for a quantity)."""
        target = prop
        if "$ref" in prop:
            target = spec["$defs"][prop["$ref"].rsplit("/", 1)[-1]]
        text = prop.get("description") or target.get("description") or "a value"
        if target.get("x-kind"):
            text += f" ({_expected(target['x-kind'])})"
        return text

    def _inertia_keys(self, vehicle, where):
        """Exactly one way of giving the yaw inertia."""
        given = [k for k in ("yaw_inertia", "radius_of_gyration", "body_style") if k in vehicle]
        curb = [k for k in ("curb_mass", "curb_yaw_inertia") if k in vehicle]
        expected = ("exactly one of yaw_inertia, radius_of_gyration, curb_mass with curb_yaw_inertia, or body_style "
                    "(a default radius of gyration with its uncertainty)")
        if len(curb) == 1:
            other = ({"curb_mass", "curb_yaw_inertia"} - set(curb)).pop()
            self.add("schema", f"{where}.{curb[0]}", f"{curb[0]} is given without {other}",
                     "both curb_mass and curb_yaw_inertia (inertia = curb_yaw_inertia / curb_mass * mass)")
        options = given + (["curb_mass + curb_yaw_inertia"] if curb else [])
        if not options:
            self.add("schema", where, "no yaw inertia is given", expected)
        elif len(options) > 1:
            self.add("schema", where, f"the yaw inertia is given {len(options)} ways ({', '.join(options)})", expected)

    def _speed_keys(self, speed, where):
        """A speed is either known or unknown (with an optional prior)."""
        expected = "either known: '<speed>' or unknown: true (with an optional prior: {low, high})"
        if "known" in speed and "unknown" in speed:
            self.add("schema", where, "gives both 'known' and 'unknown'", expected)
        elif "known" not in speed and "unknown" not in speed:
            self.add("schema", where, "gives neither 'known' nor 'unknown'", expected)
        elif speed.get("unknown") is False:
            self.add("schema", f"{where}.unknown", "got false",
                     "unknown: true; for a fixed speed write known: '109.4 km/h' instead")
        if "known" in speed and "prior" in speed:
            self.add("schema", f"{where}.prior", "a prior is given for a known speed",
                     "a prior only with unknown: true")

    # -- stage 2: meaning

    def quantity(self, node, key, kind, where, default=None):
        """node[key] in SI (default if absent); None (and a problem) if unreadable."""
        if not isinstance(node, dict) or key not in node:
            return default
        try:
            return _to_si(node[key], kind)
        except _Bad as exc:
            self.add("meaning", where, str(exc), _expected(kind))
            return None

    def positive(self, value, where, kind, strict=True):
        if value is not None and not (value > 0 if strict else value >= 0):
            self.add("meaning", where, f"got {_fmt(value, kind)}", f"a value {'>' if strict else '>='} 0")
            return None
        return value

    def meaning_stage(self, data, *, path, sha256, stem):
        if not isinstance(data, dict):
            return None
        configuration = data.get("configuration") if data.get("configuration") in VEHICLE_COUNT else None
        vehicles = [self._vehicle(v, i) for i, v in enumerate(_list(data.get("vehicles")))]
        names = self._names(data)
        self._configuration(configuration, data, vehicles)
        collision = self._collision(data.get("collision"), configuration)
        raw_collision = data.get("collision") if isinstance(data.get("collision"), dict) else {}
        if raw_collision.get("effects") and data.get("schema_version") == "1.0":
            self.add("meaning", "schema_version", "got '1.0' with collision.effects",
                     "'1.1' (collision.effects is new in schema 1.1)")
        new_in_12 = [f"vehicles[{i}].uncertainty" for i, v in enumerate(_list(data.get("vehicles")))
                     if isinstance(v, dict) and "uncertainty" in v]
        new_in_12 += ["collision.discrepancy"] if "discrepancy" in raw_collision else []
        new_in_12 += [f"vehicles[{i}].post_impact" for i, v in enumerate(_list(data.get("vehicles")))
                      if isinstance(v, dict) and "post_impact" in v]
        new_in_12 += ["scene"] if "scene" in data else []
        new_in_12 += [f"evidence[{i}] ({e['kind']})" for i, e in enumerate(_list(data.get("evidence")))
                      if isinstance(e, dict) and e.get("kind") in _SCENE_FILE_KINDS]
        if new_in_12 and data.get("schema_version") in ("1.0", "1.1"):
            self.add("meaning", "schema_version", f"got {data.get('schema_version')!r} with {', '.join(new_in_12)}",
                     "'1.2' (vehicle uncertainty, collision.discrepancy, post_impact, scene and scene evidence "
                     "are new in schema 1.2)")
        impact_point = self._point(_get(data, "scene", "impact_point"), "scene.impact_point", (0.0, 0.0))
        evidence = self._evidence(data, names, vehicles)
        sampler = self._sampler(data.get("sampler"))
        if self.problems:
            return None
        return Case(
            path=path,
            sha256=sha256,
            name=data.get("name", stem),
            description=data.get("description", ""),
            configuration=configuration,
            vehicles=tuple(vehicles),
            collision=collision,
            evidence=tuple(evidence),
            sampler=sampler,
            impact_point=impact_point,
        )

    def _vehicle(self, raw, i):
        if not isinstance(raw, dict):
            return None
        where = f"vehicles[{i}]"
        mass = self.positive(self.quantity(raw, "mass", "mass", f"{where}.mass"), f"{where}.mass", "mass")
        inertia, inertia_source, k_sd = self._inertia(raw, where, mass)
        heading = self.quantity(raw, "heading", "angle", f"{where}.heading")
        centre = raw.get("impact_centre")
        d = self.positive(self.quantity(centre, "d", "length", f"{where}.impact_centre.d"),
                          f"{where}.impact_centre.d", "length", strict=False)
        phi = self.quantity(centre, "phi", "angle", f"{where}.impact_centre.phi")
        phi_where = f"{where}.impact_centre.phi"
        if phi is not None:
            if phi > math.pi and phi - math.pi < 1e-12:
                phi = math.pi  # '180 deg' read with round-off
            if not -math.pi < phi <= math.pi:
                self.add("meaning", phi_where, f"got {_fmt(phi, 'angle')}",
                         "an angle in (-180, 180] deg, counter-clockwise from the heading (> 0 on the vehicle's left)")
                phi = None
            elif i == 0 and phi == 0:
                self.add("meaning", phi_where,
                         "got 0 deg: vehicle 1's engaged side is undefined, and it sets the sense of the Γ bounds",
                         "a non-zero angle: > 0 if vehicle 1 is struck on its left, < 0 on its right")
                phi = None
        travel = self.quantity(raw, "travel_angle", "angle", f"{where}.travel_angle", default=0.0)
        speed = self._speed(raw.get("speed"), f"{where}.speed")
        uncertainty = self._uncertainty(raw.get("uncertainty"), f"{where}.uncertainty")
        if k_sd and "radius_of_gyration" not in (raw.get("uncertainty") or {}):
            uncertainty += (("radius_of_gyration", k_sd),)  # a body-style default is uncertain unless told
        post_impact = self._post_impact(raw.get("post_impact"), f"{where}.post_impact")
        values = (mass, inertia, heading, d, phi, speed, travel)
        if any(v is None for v in values) or not isinstance(raw.get("name"), str) or post_impact is False:
            return None
        return VehicleSpec(
            name=raw["name"], mass=mass, inertia=inertia, heading=_wrap(heading), d=d, phi=phi, speed=speed,
            travel_angle=_wrap(travel), assumptions=raw.get("assumptions", ""), inertia_source=inertia_source,
            uncertainty=uncertainty, post_impact=post_impact,
        )

    def _post_impact(self, raw, where):
        """A :class:`PostImpactSpec`, None if absent, False if it has problems (reported)."""
        if raw is None:
            return None
        if not isinstance(raw, dict):
            return False  # reported by the schema stage
        from .surfaces import ROLLING_RESISTANCE, SURFACES, WHEEL_STATES, WHEELS

        ok = True
        surface = raw.get("surface")
        if surface not in SURFACES:
            return False  # reported by the schema stage (enum, required)
        low, high, source = SURFACES[surface]
        if "friction" in raw:
            pair = raw["friction"]
            vals = [self.quantity({"v": x}, "v", "dimensionless", f"{where}.friction[{j}]") for j, x in enumerate(pair)]
            if None in vals:
                ok = False
            elif not 0 < vals[0] < vals[1] <= 1.5:
                self.add("meaning", f"{where}.friction", f"got [{vals[0]:.6g}, {vals[1]:.6g}]",
                         "[low, high] with 0 < low < high <= 1.5 (a drag factor of a locked tire)")
                ok = False
            else:
                low, high, source = vals[0], vals[1], SIGMA_FROM_FILE
        rolling = self.quantity(raw, "rolling_resistance", "dimensionless", f"{where}.rolling_resistance",
                                default=ROLLING_RESISTANCE)
        if rolling is not None and not 0 <= rolling < low:
            self.add("meaning", f"{where}.rolling_resistance", f"got {rolling:.6g}",
                     f"a coefficient in [0, {low:.3g}) (below the drag factor's lower end)")
            rolling = None
        axles = raw.get("axles") if isinstance(raw.get("axles"), dict) else {}
        geom = [self.positive(self.quantity(axles, k, "length", f"{where}.axles.{k}"), f"{where}.axles.{k}", "length")
                for k in ("front", "rear", "track")]
        wheels_raw = raw.get("wheels") if isinstance(raw.get("wheels"), dict) else {}
        wheels = []
        for w in WHEELS:
            item = wheels_raw.get(w, "rolling")
            at = f"{where}.wheels.{w}"
            spec = {"state": item} if isinstance(item, str) else item if isinstance(item, dict) else {}
            state = spec.get("state")
            if state not in WHEEL_STATES:
                return False  # reported by the schema stage
            brake = {"rolling": 0.0, "locked": 1.0, "damaged": 0.5, "steer_locked": 0.0}[state]
            if "drag" in spec:
                if state != "damaged":
                    self.add("meaning", f"{at}.drag", f"got drag for a {state!r} wheel",
                             "drag only for state: damaged (rolling is 0, locked is 1)")
                    ok = False
                b = self.quantity(spec, "drag", "dimensionless", f"{at}.drag")
                if b is not None and not 0 < b < 1:
                    self.add("meaning", f"{at}.drag", f"got {b:.6g}", "a fraction in (0, 1) of a locked tire's drag")
                    b = None
                ok, brake = (ok, b) if b is not None else (False, brake)
            steer = self.quantity(spec, "steer", "angle", f"{at}.steer", default=0.0)
            if "steer" in spec and state in ("rolling", "locked"):
                self.add("meaning", f"{at}.steer", f"got a steer angle for a {state!r} wheel",
                         "steer only for state: steer_locked or damaged")
                ok = False
            if state == "steer_locked" and "steer" not in spec:
                self.add("meaning", f"{at}", "a steer_locked wheel without its steer angle",
                         "steer: '<angle>' (counter-clockwise from the heading, e.g. '15 deg')")
                ok = False
            if steer is None or (steer is not None and abs(steer) > math.pi / 2):
                if steer is not None:
                    self.add("meaning", f"{at}.steer", f"got {_fmt(steer, 'angle')}", "an angle within [-90, 90] deg")
                ok = False
                steer = 0.0
            wheels.append((state, float(brake), float(steer)))
        if not ok or None in geom or rolling is None:
            return False
        return PostImpactSpec(surface, (float(low), float(high)), source, float(rolling), *map(float, geom),
                              tuple(wheels))

    def _point(self, raw, where, default=None):
        """(x, y) in m from a mapping {x, y}; default if absent; None (reported) if unreadable."""
        if raw is None:
            return default
        if not isinstance(raw, dict) or set(raw) != {"x", "y"}:
            self.add("meaning", where, f"got {raw!r}", "a point {x: '<length>', y: '<length>'} in the scene frame")
            return None
        x, y = (self.quantity(raw, k, "length", f"{where}.{k}") for k in ("x", "y"))
        return None if None in (x, y) else (x, y)

    _UNCERTAIN_KINDS = {"mass": "mass", "radius_of_gyration": "length", "heading": "angle", "d": "length",
                        "phi": "angle"}

    def _uncertainty(self, raw, where):
        """``((input, sd), ...)`` in SI from a vehicle's ``uncertainty`` block (schema 1.2)."""
        if not isinstance(raw, dict):
            return ()
        out = []
        for name, kind in self._UNCERTAIN_KINDS.items():
            if name in raw:
                sd = self.positive(self.quantity(raw, name, kind, f"{where}.{name}"), f"{where}.{name}", kind,
                                   strict=False)
                if sd is not None and sd > 0:
                    out.append((name, float(sd)))
        return tuple(out)

    def _inertia(self, raw, where, mass):
        """``(inertia, how it was obtained, sd of k or 0)``; ``(None, "", 0)`` if unreadable (reported)."""
        def get(key, kind):
            return self.positive(self.quantity(raw, key, kind, f"{where}.{key}"), f"{where}.{key}", kind)

        if "yaw_inertia" in raw:
            value = get("yaw_inertia", "inertia")
            return value, f"yaw_inertia {raw['yaw_inertia']} (given)", 0.0
        if "radius_of_gyration" in raw:
            k = get("radius_of_gyration", "length")
            if k is None or mass is None:
                return None, "", 0.0
            return k * k * mass, f"radius_of_gyration {raw['radius_of_gyration']}: inertia = k^2 * mass", 0.0
        if "curb_mass" in raw and "curb_yaw_inertia" in raw:
            m_curb, i_curb = get("curb_mass", "mass"), get("curb_yaw_inertia", "inertia")
            if None in (m_curb, i_curb, mass):
                return None, "", 0.0
            return (i_curb / m_curb * mass,
                    f"curb_yaw_inertia {raw['curb_yaw_inertia']} at curb_mass {raw['curb_mass']}, "
                    "scaled to the mass: inertia = I_curb / m_curb * mass (Eq. 2)", 0.0)
        if "body_style" in raw:
            styles = body_styles()["styles"]
            style = raw["body_style"]
            if style not in styles:
                self.add("meaning", f"{where}.body_style", f"got {style!r}", f"one of {', '.join(styles)}")
                return None, "", 0.0
            if mass is None:
                return None, "", 0.0
            k, sd, n = (styles[style][key] for key in ("radius_of_gyration_m", "sd_m", "n"))
            return (k * k * mass, f"body_style {style}: radius of gyration {k:.3f} +- {sd:.3f} m, the default for "
                    f"this style ({n} Appendix 2 barrier test{'s' if n != 1 else ''}; "
                    "data/radius-of-gyration-by-body-style.yaml); inertia = k^2 * mass", sd)
        return None, "", 0.0  # reported by the schema stage

    def _speed(self, raw, where):
        if not isinstance(raw, dict):
            return None
        if "known" in raw:
            known = self.positive(self.quantity(raw, "known", "speed", f"{where}.known"), f"{where}.known", "speed",
                                  strict=False)
            return None if known is None else SpeedSpec(known, known, known)
        if raw.get("unknown") is not True:
            return None  # reported by the schema stage
        prior = raw.get("prior", {})
        low = self.quantity(prior, "low", "speed", f"{where}.prior.low", default=DEFAULT_SPEED_PRIOR[0])
        high = self.quantity(prior, "high", "speed", f"{where}.prior.high", default=DEFAULT_SPEED_PRIOR[1])
        low = self.positive(low, f"{where}.prior.low", "speed", strict=False)
        if low is None or high is None:
            return None
        if not low < high:
            self.add("meaning", f"{where}.prior", f"got low {_fmt(low, 'speed')} and high {_fmt(high, 'speed')}",
                     "low < high")
            return None
        return SpeedSpec(None, low, high)

    def _names(self, data):
        """{name: index} of the vehicles; duplicates reported."""
        names = {}
        for i, raw in enumerate(_list(data.get("vehicles"))):
            name = raw.get("name") if isinstance(raw, dict) else None
            if not isinstance(name, str):
                continue
            if name in names:
                self.add("meaning", f"vehicles[{i}].name",
                         f"name {name!r} is already used by vehicles[{names[name]}]", "a unique name for each vehicle")
            else:
                names[name] = i
        return names

    def _configuration(self, configuration, data, vehicles):
        if configuration is None or not isinstance(data.get("vehicles"), list):
            return
        n, wanted = len(data["vehicles"]), VEHICLE_COUNT[configuration]
        if n != wanted:
            note = " (the barrier itself is not listed)" if configuration == "barrier" else ""
            self.add("meaning", "vehicles", f"got {n} vehicle{'s' if n != 1 else ''} for configuration {configuration!r}",
                     f"exactly {wanted}{note}")
        speeds = [raw.get("speed") for raw in data["vehicles"] if isinstance(raw, dict)]
        if speeds and all(isinstance(s, dict) and "known" in s for s in speeds):
            self.add("meaning", "vehicles", "every speed is known: there is nothing to reconstruct",
                     "at least one vehicle with speed: {unknown: true}")

    def _collision(self, raw, configuration):
        if not isinstance(raw, dict):
            return None
        group = raw.get("prior_group")
        if configuration and group in (g for gs in PRIOR_GROUPS.values() for g in gs) and group not in PRIOR_GROUPS[configuration]:
            self.add("meaning", "collision.prior_group", f"got {group!r} for configuration {configuration!r}",
                     f"one of {', '.join(map(repr, PRIOR_GROUPS[configuration]))}")
        priors = raw.get("priors") if isinstance(raw.get("priors"), dict) else {}
        priors_file = None
        if isinstance(priors.get("file"), str) and priors["file"]:
            file = Path(priors["file"]).expanduser()
            file = (file if file.is_absolute() else self.folder / file).resolve()
            if not file.is_file():
                self.add("meaning", "collision.priors.file", f"got {priors['file']!r}, but {file} is not a file",
                         "the path of a prior file (a relative path is read from the case file's folder)")
            priors_file = str(file)
        version = priors.get("version")
        bounds = raw.get("bounds") if isinstance(raw.get("bounds"), dict) else {}
        e = self._bounds(bounds, "e", "dimensionless", DEFAULT_E_BOUNDS)
        mu_frac = self._bounds(bounds, "mu_frac", "dimensionless", DEFAULT_MU_FRAC_BOUNDS)
        gamma = self._bounds(bounds, "gamma", "angle", DEFAULT_GAMMA_BOUNDS)
        effects = self._effects(raw.get("effects"))
        if not isinstance(group, str) or None in (e, mu_frac, gamma) or effects is None:
            return None
        return CollisionSpec(group, priors_file, version, e, mu_frac, gamma, effects,
                             raw.get("discrepancy", "priors"))

    def _effects(self, raw):
        """Effects of a case: each loadable, not a measurement-stage effect, parameters known and in bounds."""
        if not isinstance(raw, list) or not raw:
            return ()
        from .effects import BUILTIN, load_effects

        out, ok = [], True
        for i, item in enumerate(raw):
            where = f"collision.effects[{i}]"
            if not isinstance(item, dict) or not isinstance(item.get("effect"), str):
                return None  # reported by the schema stage
            spec = item["effect"]
            if spec not in BUILTIN:
                path = Path(spec.partition(":")[0]).expanduser()
                path = path if path.is_absolute() else self.folder / path
                spec = str(path.resolve()) + (":" + spec.partition(":")[2] if ":" in spec else "")
            try:
                (effect,) = load_effects([spec])
            except (InputError, ValueError) as exc:
                self.add("meaning", f"{where}.effect", f"got {item['effect']!r}: {exc}",
                         f"one of {sorted(BUILTIN)} or a .py file defining one EFFECT")
                ok = False
                continue
            if effect.stage == "measurement":
                self.add("meaning", f"{where}.effect", f"{effect.name!r} is a measurement-stage effect",
                         "an impulse- or motion-stage effect (a measurement effect describes a test instrument)")
                ok = False
                continue
            known = {p.name: p for p in effect.params}
            fixed, normal = [], []
            for j, par in enumerate(item.get("params") or []):
                at = f"{where}.params[{j}]"
                name = par.get("name") if isinstance(par, dict) else None
                if name not in known:
                    self.add("meaning", f"{at}.name", f"got {name!r}", f"one of {sorted(known)} (effect {effect.name!r})")
                    ok = False
                    continue
                p = known[name]
                has_value, has_normal = "value" in par, "mean" in par or "sd" in par
                if has_value == has_normal or (has_normal and not ("mean" in par and "sd" in par)):
                    self.add("meaning", at, f"got keys {sorted(par)}", "either value, or mean and sd")
                    ok = False
                    continue
                centre = par["value"] if has_value else par["mean"]
                if not (p.low <= centre <= p.high):
                    self.add("meaning", at, f"{name} = {centre!r} {p.unit}", f"within [{p.low}, {p.high}] {p.unit}")
                    ok = False
                    continue
                (fixed.append((name, float(par["value"]))) if has_value
                 else normal.append((name, float(par["mean"]), float(par["sd"]))))
            out.append(EffectSpec(spec, tuple(fixed), tuple(normal)))
        return tuple(out) if ok else None

    def _bounds(self, bounds, key, kind, default):
        where = f"collision.bounds.{key}"
        pair = bounds.get(key)
        if pair is None:
            return default
        if not isinstance(pair, list) or len(pair) != 2:
            return None  # reported by the schema stage
        values = []
        for j, item in enumerate(pair):
            try:
                values.append(_to_si(item, kind))
            except _Bad as exc:
                self.add("meaning", f"{where}[{j}]", str(exc), _expected(kind))
                values.append(None)
        if None in values:
            return None
        low, low_ok, high, high_ok = _BOUND_RANGES[key]
        lo, hi = values
        inside = [(low < v or (low_ok and v == low)) and (v < high or (high_ok and v == high)) for v in values]
        if not all(inside):
            shown = (f"[{lo / DEG:.6g} deg, {hi / DEG:.6g} deg]" if kind == "angle" else f"[{lo:.6g}, {hi:.6g}]")
            allowed = {"e": "within [0, 1]", "mu_frac": "within (0, 1] (a fraction; write '5 %' for a percentage)",
                       "gamma": "within [0, 90] deg"}[key]
            self.add("meaning", where, f"got {shown}", f"bounds {allowed}")
            return None
        if not lo < hi:
            self.add("meaning", where, f"got low {_fmt(lo, kind)} and high {_fmt(hi, kind)}", "low < high")
            return None
        return (lo, hi)

    def _evidence(self, data, names, vehicles):
        items = data.get("evidence")
        if not isinstance(items, list):
            return []
        if not items:
            self.add("meaning", "evidence", "got an empty list", "at least one evidence item")
        out, seen = [], {}
        for i, raw in enumerate(items):
            if not isinstance(raw, dict):
                continue
            where = f"evidence[{i}]"
            kind = raw.get("kind") if raw.get("kind") in EVIDENCE_KINDS else None
            name = raw.get("vehicle")
            index = names.get(name) if isinstance(name, str) else None
            if isinstance(name, str) and index is None:
                known = list(names)
                close = _close(name, known)
                hint = f" (did you mean {_quote_list(close)}?)" if close else ""
                self.add("meaning", f"{where}.vehicle", f"got {name!r}, which names no vehicle{hint}",
                         f"the name of a vehicle: {', '.join(map(repr, known)) or 'none defined'}")
            if kind is None:
                continue  # reported by the schema stage
            if index is not None:
                if kind in _SCENE_FILE_KINDS and index < len(vehicles) and vehicles[index] is not None \
                        and vehicles[index].post_impact is None:
                    self.add("meaning", where, f"{kind} evidence for {name!r}, which has no post_impact",
                             f"vehicles[{index}].post_impact: {{surface, axles, wheels}} (how it moves to rest)")
                if (kind, index) in seen and kind != "path_point":  # many points of one path are fine
                    self.add("meaning", where, f"duplicates evidence[{seen[kind, index]}] ({kind} of {name!r})",
                             "each (kind, vehicle) once")
                seen.setdefault((kind, index), i)
                if kind == "speed" and isinstance(_get(data, "vehicles", index, "speed"), dict) \
                        and "known" in data["vehicles"][index]["speed"]:
                    self.add("meaning", where, f"speed evidence for {name!r}, whose speed is fixed (speed.known)",
                             "speed evidence only for a vehicle with speed: {unknown: true}")
            spec = EVIDENCE_KINDS[kind]
            if "wheel" in raw and kind != "path_point":
                self.add("meaning", f"{where}.wheel", f"got wheel for {kind} evidence", "wheel only with path_point")
            if spec.items:
                out.extend(self._scene_point(raw, kind, spec, index, where))
                continue
            value = self.quantity(raw, "value", spec.quantity, f"{where}.value")
            if value is not None and spec.nonnegative and value < 0:
                self.add("meaning", f"{where}.value", f"got {_fmt(value, spec.quantity)}", f"{kind} >= 0 (a magnitude)")
                value = None
            if value is not None and spec.quantity == "angle":
                value = _wrap(value)
            sigma, sigma_source = self._sigma(raw, kind, spec, value, where)
            if None in (value, sigma, index):
                continue
            out.append(Evidence(kind, index, value, sigma, sigma_source, raw.get("source", "")))
        return out

    def _scene_point(self, raw, kind, spec, index, where):
        """The two items (x, y) of a rest_position or path_point entry."""
        point = self._point(raw.get("value"), f"{where}.value")
        given = raw.get("sigma")
        if isinstance(given, dict):
            sig = self._point(given, f"{where}.sigma")
            source = SIGMA_FROM_FILE
        elif given is None:
            sig, source = (spec.default_sigma, spec.default_sigma), spec.sigma_source
        else:
            s = self.quantity(raw, "sigma", "length", f"{where}.sigma")
            sig, source = (None if s is None else (s, s)), SIGMA_FROM_FILE
        if sig is not None and not min(sig) > 0:
            self.add("meaning", f"{where}.sigma", f"got {given!r}", "sigma > 0 (one standard deviation, a length "
                     "for both coordinates or {x, y})")
            sig = None
        if None in (point, sig, index):
            return []
        wheel = raw.get("wheel", "") if kind == "path_point" else ""
        extra = {"point": point, "wheel": wheel} if kind == "path_point" else {}
        return [Evidence(item, index, point[j], sig[j], source, raw.get("source", ""), **extra)
                for j, item in enumerate(spec.items)]

    def _sigma(self, raw, kind, spec, value, where):
        where = f"{where}.sigma"
        given = raw.get("sigma")
        if given is None:
            if spec.sigma_source is None:
                self.add("meaning", where, f"no sigma for {kind} evidence, which has no documented default",
                         f"sigma: one standard deviation, {_expected(spec.quantity)}")
                return None, None
            if spec.default_sigma is not None:
                return spec.default_sigma, spec.sigma_source
            if value is None:
                return None, None
            sigma = spec.default_sigma_relative * abs(value)
            if sigma <= 0:
                self.add("meaning", where, f"the default sigma, {100 * spec.default_sigma_relative:g} % of |value|, is 0 "
                         "because the value is 0", "an explicit sigma > 0")
                return None, None
            return sigma, spec.sigma_source
        if isinstance(given, str) and given.strip().endswith("%") and spec.quantity != "angle":
            try:
                fraction = _to_si(given, "dimensionless")
            except _Bad as exc:
                self.add("meaning", where, str(exc), "a percentage of |value| such as '10 %', or "
                         + _expected(spec.quantity))
                return None, None
            if value is None:
                return None, None
            sigma, source = fraction * abs(value), f"{SIGMA_FROM_FILE} ({given.strip()} of |value|)"
        else:
            sigma, source = self.quantity(raw, "sigma", spec.quantity, where), SIGMA_FROM_FILE
            if sigma is None:
                return None, None
        if not sigma > 0:
            self.add("meaning", where, f"got {given!r} (= {_fmt(sigma, spec.quantity)})",
                     "sigma > 0 (one standard deviation)")
            return None, None
        return sigma, source

    def _sampler(self, raw):
        if raw is None:
            return SamplerSpec()
        if not isinstance(raw, dict):
            return None
        defaults = asdict(SamplerSpec())
        values = {k: raw.get(k, v) for k, v in defaults.items()}
        try:
            for k in ("chains", "warmup", "draws", "seed"):
                values[k] = int(values[k])
            values["target_accept"] = float(values["target_accept"])
        except (TypeError, ValueError):
            return None  # reported by the schema stage
        return SamplerSpec(**values)


def _positions(data):
    """{key path: rank in the file} (YAML mappings keep their order)."""
    out = {}

    def walk(node, parts):
        out.setdefault(_path(parts) if parts else "", len(out))
        if isinstance(node, dict):
            for key, value in node.items():
                walk(value, parts + [key])
        elif isinstance(node, list):
            for i, value in enumerate(node):
                walk(value, parts + [i])

    walk(data, [])
    return out


@lru_cache(maxsize=1)
def body_styles():
    """The shipped default radii of gyration by body style (:func:`bayes_sideswipe.paper.body_style_text`)."""
    from importlib import resources

    import yaml

    return yaml.safe_load(resources.files("bayes_sideswipe").joinpath(
        "data", "radius-of-gyration-by-body-style.yaml").read_text(encoding="utf-8"))


def _list(value):
    return value if isinstance(value, list) else []


def _get(data, *keys):
    for key in keys:
        try:
            data = data[key]
        except (KeyError, IndexError, TypeError):
            return None
    return data
