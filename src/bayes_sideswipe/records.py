"""Test records: crash tests as CSV files, one row per vehicle (schema 1.1).

The columns, their types, physical kinds, default units and allowed ranges are
declared once, in the JSON Schema ``schemas/test_record-1.1.json`` (one row =
one JSON object, values in SI). ``docs/test-records.md`` documents it as a
table.

A header may carry a unit: ``v0 [mph]``, ``phi [deg]``, ``mu_frac [%]`` (any
pint unit string). A header without one is read in the column's default unit,
which is SI. Everything returned is SI: m, kg, s, rad, fractions.

Reading validates twice, as pyhf and cabinetry do:

1. *schema*: every header names a known column (unknown ones are refused
   with the closest known names), its unit has the right dimension, every
   cell has the declared type, required cells are filled;
2. *meaning*: values within their ranges (``mass > 0``, ``0 <= e <= 1``...),
   each (test_id, vehicle_label) appears once, and every row carries at least
   one complete set of post-impact measurements.

All problems of both stages are collected and raised together as one
:class:`~bayes_sideswipe.errors.RecordError`; each line names the file, the
data row (1-based, header excluded) with its test_id, the column and what was
expected.

Frame and signs
---------------
Every kinematic column of a row is in that vehicle's own pre-impact frame:
x along its heading, y to its left, yaw counter-clockwise positive seen from
above. The paper's Appendix 2 reports *changes* instead (``dvx_reported`` =
v0 - V_x, ``dvy_reported`` positive to the vehicle's right, ``omega`` = Ω);
where a row gives those but not the post-impact velocities, they are filled in:

    vx_post = v0 - dvx_reported,  vy_post = vy0 - dvy_reported,
    omega_post = omega0 + omega.
"""

import csv
import difflib
import json
import math
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import pandas as pd

from ._schema import load_versioned_schema
from .errors import RecordError
from .units import SI_UNITS, registry, to_si

SCHEMA_VERSION = "1.1"
"""Version of the test-record schema implemented here."""

_SCHEMA_FILE = f"test_record-{SCHEMA_VERSION}.json"
_HEADER = re.compile(r"^\s*(?P<name>[^\[\]]*?)\s*(?:\[(?P<unit>[^\[\]]*)\])?\s*$")
_LOWER = {"minimum": "<=", "exclusiveMinimum": "<"}  # JSON Schema keyword -> "limit OP value"
_UPPER = {"maximum": "<=", "exclusiveMaximum": "<"}  # JSON Schema keyword -> "value OP limit"
_TRUE = {"true", "t", "yes", "y", "1"}
_FALSE = {"false", "f", "no", "n", "0"}


@lru_cache(maxsize=1)
def _schema():
    """The shipped schema, itself checked to be valid JSON Schema (2020-12)."""
    return load_versioned_schema(_SCHEMA_FILE, SCHEMA_VERSION, "records.py")


def schema():
    """A copy of the test-record schema (a JSON Schema dict)."""
    return json.loads(json.dumps(_schema()[0]))


@dataclass(frozen=True)
class _Problem:
    stage: str  # "schema" or "meaning"
    where: str  # "data row 3 (test_id 'CF11002'), column 'v0 [mph]'"
    what: str  # what was found and what was expected


@dataclass(frozen=True)
class _Column:
    label: str  # the header as written, e.g. "v0 [mph]"
    name: str  # canonical name, e.g. "v0"
    position: int  # index of the column in the input
    factor: float  # a number in the header's unit times this is SI


# --------------------------------------------------------------------------
# public API


def read_test_records(path):
    """Read a test-record CSV, validate it and return a DataFrame in SI.

    The result has one column per schema column (canonical names, no units;
    missing optional values are NaN, or None in text columns), rows in file order, and
    ``attrs`` ``source`` (the path) and ``schema_version``. Nothing is written.
    Raises :class:`RecordError` listing every problem found.
    """
    path = Path(path)
    source = str(path)
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:
            lines = [row for row in csv.reader(f) if any(cell.strip() for cell in row)]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise RecordError(f"{source}: cannot read test records: {exc}") from None
    if not lines:
        raise RecordError(f"{source}: empty file; expected a header row and at least one data row")
    header, rows = lines[0], lines[1:]
    ragged = [
        _Problem("schema", f"data row {i}", f"has {len(row)} fields; expected {len(header)} like the header")
        for i, row in enumerate(rows, start=1)
        if len(row) != len(header)
    ]
    if ragged:
        _raise(ragged, source)
    frame = pd.DataFrame(rows, columns=header, dtype=object)
    return validate_records(frame, source=source)


def validate_records(df, source="<records>"):
    """Validate test records and return them normalised to SI.

    ``df`` has one row per vehicle; its column labels are schema names,
    optionally with a unit (``"v0 [mph]"``); cells are strings or numbers
    (empty/NaN = missing). ``source`` names the data in error messages.
    Returns a new DataFrame as :func:`read_test_records` does; ``df`` is not
    modified. Raises :class:`RecordError` listing every problem found.
    """
    spec, validator = _schema()
    problems = []
    columns = _check_header(list(df.columns), spec, problems)
    records = []
    for number, values in enumerate(df.itertuples(index=False, name=None), start=1):
        records.append(_check_row(number, values, columns, spec, validator, problems))
    _check_unique(records, problems)
    _check_measurements(records, spec, problems)
    _check_instruments(records, spec, problems)
    if problems:
        _raise(problems, source)
    out = _to_frame(records, spec)
    out.attrs["source"] = source
    out.attrs["schema_version"] = SCHEMA_VERSION
    return out


# --------------------------------------------------------------------------
# stage 1: schema (header, types, required values)


def _check_header(labels, spec, problems):
    """Parse ``name [unit]`` headers; refuse unknown names and wrong units."""
    known = spec["properties"]
    columns, seen = [], {}
    for position, label in enumerate(labels):
        match = _HEADER.match(str(label))
        name, unit = (match["name"], (match["unit"] or "").strip()) if match else (str(label), "")
        where = f"header, column {str(label)!r}"
        if name not in known:
            close = _close_matches(name, known)
            hint = f"did you mean {' or '.join(map(repr, close))}?" if close else f"known columns: {', '.join(known)}"
            problems.append(_Problem("schema", where, f"unknown column {name!r}; {hint}"))
            continue
        if name in seen:
            problems.append(_Problem("schema", where, f"column {name!r} appears twice (also as {seen[name]!r}); expected it once"))
            continue
        seen[name] = label
        kind = known[name].get("x-kind")
        factor = 1.0
        if kind is None and unit:
            problems.append(_Problem("schema", where, f"column {name!r} takes no unit, got [{unit}]"))
            continue
        if kind is not None:
            try:
                factor = _unit_factor(kind, unit or known[name]["x-unit"])
            except ValueError as exc:
                problems.append(_Problem("schema", where, f"unit [{unit}] {exc}"))
                continue
        columns.append(_Column(str(label), name, position, factor))
    for name in spec["required"]:
        if name not in seen:
            problems.append(_Problem(
                "schema", f"header, column {name!r}",
                f"required column {name!r} is missing; expected a column named {name!r} (optionally with a unit)",
            ))
    return columns


def _close_matches(name, known):
    """Known column names a misspelt ``name`` probably meant (same letters, prefixes, similar)."""
    lower = name.lower()
    exact = [k for k in known if k == lower]
    prefix = [k for k in known if lower and (k.startswith(lower) or lower.startswith(k + "_"))]
    similar = difflib.get_close_matches(lower, known, n=3, cutoff=0.5)
    return list(dict.fromkeys(exact + prefix + similar))[:4]


def _unit_factor(kind, unit):
    """SI value of one ``unit`` of a column of ``kind``; ValueError says what was expected.

    pint treats radians as dimensionless, so it would accept ``e [deg]`` or
    ``omega [Hz]``; angle kinds must therefore contain an angle unit and other
    kinds must not.
    """
    target = SI_UNITS[kind]
    what = kind.replace("_", " ")
    expected = f"is not {'an' if what[0] in 'aeiou' else 'a'} {what} unit; expected a unit convertible to {target or 'a pure number, or %'}"
    try:
        factor = to_si(1.0, kind, default_unit=unit or None)
        root = str(registry().get_root_units(unit or "dimensionless")[1])
    except RecordError:
        raise ValueError(expected) from None
    if ("radian" in root) != (kind in ("angle", "yaw_rate")):
        raise ValueError(expected)
    return factor


def _is_missing(value):
    if value is None:
        return True
    if isinstance(value, str):
        return value.strip() == ""
    try:
        return bool(pd.isna(value))
    except (TypeError, ValueError):
        return False


def _convert(value, column, prop):
    """One cell to its declared type (numbers to SI); raises ValueError with what was expected."""
    kind = prop["type"]
    text = value.strip() if isinstance(value, str) else value
    if kind == "string":
        return str(text)
    if kind == "boolean":
        if isinstance(text, bool):
            return text
        word = str(text).strip().lower()
        if word in _TRUE:
            return True
        if word in _FALSE:
            return False
        raise ValueError("expected true or false")
    if isinstance(text, bool):
        raise ValueError(f"expected a{'n integer' if kind == 'integer' else ' number'}, not a boolean")
    try:
        number = float(text)
    except (TypeError, ValueError):
        number = math.nan
    if not math.isfinite(number):
        raise ValueError(f"expected a{'n integer' if kind == 'integer' else ' finite number'}")
    if kind == "integer":
        if not number.is_integer():
            raise ValueError("expected an integer")
        return int(number)
    return number * column.factor


def _where(number, test_id, label=None):
    who = f"data row {number}" + (f" (test_id {test_id!r})" if test_id else "")
    return who + (f", column {label!r}" if label else "")


def _check_row(number, values, columns, spec, validator, problems):
    """One row to a record dict in SI. Types and required values are stage 1;
    the ranges declared in the schema (checked by jsonschema) are stage 2."""
    props = spec["properties"]
    cells = {c.name: values[c.position] for c in columns}
    label_of = {c.name: c.label for c in columns}
    test_id = None if _is_missing(cells.get("test_id")) else str(cells["test_id"]).strip()

    record, unreadable = {}, set()
    for column in columns:
        value = cells[column.name]
        if _is_missing(value):
            continue
        try:
            record[column.name] = _convert(value, column, props[column.name])
        except ValueError as exc:
            unreadable.add(column.name)
            problems.append(_Problem("schema", _where(number, test_id, column.label), f"got {value!r}; {exc}"))
    for name, prop in props.items():
        if name not in record and name not in unreadable and "default" in prop:
            record[name] = prop["default"]
    for name in spec["required"]:
        if name in label_of and name not in record and name not in unreadable:
            problems.append(_Problem(
                "schema", _where(number, test_id, label_of[name]),
                f"missing value; column {name!r} is required ({props[name]['description']})",
            ))

    for error in validator.iter_errors(record):
        if error.validator == "required":  # reported above, where defaults are known
            continue
        name = error.path[0]
        label = label_of.get(name, name)
        shown = cells.get(name, record[name])
        where = _where(number, test_id, label)
        if error.validator in _LOWER or error.validator in _UPPER:
            problems.append(_Problem("meaning", where, _range_message(name, props[name], shown, record[name], label)))
        elif error.validator == "enum":
            allowed = ", ".join(map(repr, error.validator_value))
            problems.append(_Problem("schema", where, f"got {shown!r}; expected one of {allowed}"))
        else:
            problems.append(_Problem("schema", where, f"got {shown!r}; {error.message}"))
    return number, test_id, record


def _range_text(name, prop, scale=1.0, unit=""):
    """'0 <= e <= 1', 'mass > 0 kg' from the schema's minimum/maximum keywords."""
    low = [(op, prop[k] * scale) for k, op in _LOWER.items() if k in prop]
    high = [(op, prop[k] * scale) for k, op in _UPPER.items() if k in prop]
    if low and high:
        text = f"{low[0][1]:.6g} {low[0][0]} {name} {high[0][0]} {high[0][1]:.6g}"
    elif low:
        text = f"{name} {low[0][0].replace('<', '>')} {low[0][1]:.6g}"
    else:
        text = f"{name} {high[0][0]} {high[0][1]:.6g}"
    return text + (f" {unit}" if unit else "")


def _range_message(name, prop, shown, value, label):
    """"got '150' (= 1.5); expected 0 <= e <= 1", plus a hint where a percentage was meant."""
    unit = prop.get("x-unit") or ""
    expected = _range_text(name, prop, unit=unit)
    if prop.get("x-kind") == "angle":
        expected += f" (i.e. {_range_text(name, prop, scale=180 / math.pi, unit='deg')})"
    got = f"got {shown!r}" + (f" (= {value:.6g}{' ' + unit if unit else ''})" if label != name else "")
    hint = ""
    if f"'{name} [%]'" in prop["description"] and label == name and value > 1:
        hint = f"; for a percentage write the header as '{name} [%]'"
    return f"{got}; expected {expected}{hint}"


# --------------------------------------------------------------------------
# stage 2: meaning across rows


def _check_unique(records, problems):
    """Each (test_id, vehicle_label) once."""
    rows_of = {}
    for number, test_id, record in records:
        if test_id is not None:
            rows_of.setdefault((test_id, record.get("vehicle_label")), []).append(number)
    for (test_id, label), numbers in rows_of.items():
        if len(numbers) > 1:
            listed = ", ".join(map(str, numbers[:-1])) + f" and {numbers[-1]}"
            problems.append(_Problem(
                "meaning", f"data rows {listed} (test_id {test_id!r}), columns 'test_id' and 'vehicle_label'",
                f"duplicate (test_id, vehicle_label) = ({test_id!r}, {label!r}); expected each vehicle of a test once",
            ))


def _check_measurements(records, spec, problems):
    """Every row needs at least one complete set of post-impact measurements."""
    sets = spec["x-measurement-sets"]
    alternatives = " or ".join("(" + ", ".join(cols) + ")" for cols in sets.values())
    for number, test_id, record in records:
        if not any(all(c in record for c in cols) for cols in sets.values()):
            have = [c for cols in sets.values() for c in cols if c in record]
            problems.append(_Problem(
                "meaning", _where(number, test_id, "post-impact measurements"),
                f"no complete set of post-impact measurements (has {', '.join(dict.fromkeys(have)) or 'none'}); "
                f"expected all of {alternatives}",
            ))


def _check_instruments(records, spec, problems):
    """An instrument's columns come together (a load-cell impulse needs both components, its sigma and the mass)."""
    for name, cols in spec["x-instrument-sets"].items():
        primary = cols[0] if name != "measured_phi" else "sigma_phi"
        for number, test_id, record in records:
            if primary in record or (name != "measured_phi" and any(c in record for c in cols[:-1] if c != "mass")):
                missing = [c for c in cols if c not in record]
                if missing:
                    problems.append(_Problem(
                        "meaning", _where(number, test_id, ", ".join(missing)),
                        f"instrument {name!r} is incomplete: missing {', '.join(missing)}; "
                        f"expected all of ({', '.join(cols)})"))


# --------------------------------------------------------------------------
# output


def _raise(problems, source):
    order = {"schema": 0, "meaning": 1}
    problems = sorted(problems, key=lambda p: order[p.stage])  # stable: rows stay in order
    lines = [f"  - {source}, {p.where}: {p.what} [{p.stage}]" for p in problems]
    n = len(problems)
    error = RecordError(
        f"{source}: {n} problem{'s' if n != 1 else ''} in test records "
        f"(schema test_record-{SCHEMA_VERSION}, see docs/test-records.md):\n" + "\n".join(lines)
    )
    error.problems = tuple((p.stage, p.where, p.what) for p in problems)
    raise error


def _to_frame(records, spec):
    """Records to a DataFrame with every schema column, in schema order."""
    props = spec["properties"]
    rows = [_fill_post_impact(dict(record)) for _, _, record in records]
    data = {}
    for name, prop in props.items():
        values = [row.get(name) for row in rows]
        if prop["type"] == "number":
            data[name] = pd.array([math.nan if v is None else v for v in values], dtype="float64")
        elif prop["type"] == "integer":
            data[name] = pd.array(values, dtype="Int64")
        elif prop["type"] == "boolean":
            data[name] = pd.array(values, dtype="boolean")
        else:
            data[name] = pd.Series(values, dtype=object)  # None where missing
    return pd.DataFrame(data)


def _fill_post_impact(record):
    """Post-impact velocities from the paper-style changes, where not given (frame: module docstring)."""
    if all(c in record for c in ("dvx_reported", "dvy_reported", "omega")):
        record.setdefault("vx_post", record["v0"] - record["dvx_reported"])
        record.setdefault("vy_post", record["vy0"] - record["dvy_reported"])
        record.setdefault("omega_post", record["omega0"] + record["omega"])
    return record
