"""Scenario files of every kind: ``load(path)`` reads TOML and ``parse(data)`` validates it as
a registration (seed 000, the default kind), calibration (seed 001) or targeting scenario,
raising ``ScenarioError`` with one line per bad field. Each kind's schema and its resolution to
SI specs live in ``scenarios.registration``, ``scenarios.calibration`` and
``scenarios.targeting`` (a registration scenario and its ``[targeting]`` section)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

from pydantic import ValidationError

from .calibration.schema import CalibrationScenario
from .errors import ScenarioError
from .registration.schema import Scenario
from .strict import format_errors
from .targeting.schema import TargetingScenario

KINDS = {"registration": Scenario, "calibration": CalibrationScenario,
         "targeting": TargetingScenario}


def load(path: Path):
    """Read and validate a scenario TOML file (either kind, see ``parse``)."""
    path = Path(path)
    try:
        data = tomllib.loads(read_text(path))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    return parse(data, source=str(path))


def read_text(path: Path) -> str:
    """The UTF-8 text of a scenario file; ScenarioError for anything that is not one."""
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ScenarioError(f"{path}: expected a scenario file, got a directory") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot be read: {exc.strerror}") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: expected a TOML text file, got binary data") from None


def parse(data: dict, source: str = "scenario"):
    """Validate a scenario given as a dict: a ``Scenario`` (registration, the default kind) or,
    with kind = "calibration", a ``CalibrationScenario``, with kind = "targeting", a
    ``TargetingScenario``; raises ScenarioError with one line
    per problem."""
    kind = data.get("kind", "registration")
    if not isinstance(kind, str) or kind not in KINDS:
        raise ScenarioError(f"{source}: 1 problem(s)\n  kind: expected one of "
                            f"{', '.join(map(repr, KINDS))} (got {kind!r})")
    try:
        # strict JSON mode: no string -> number or bool coercion, TOML arrays as tuples;
        # values JSON cannot hold (TOML dates) arrive as strings and are refused
        return KINDS[kind].model_validate_json(json.dumps(data, default=str), strict=True)
    except ValidationError as exc:
        raise ScenarioError(format_errors(exc, source)) from None
