"""Scenario files of either kind: ``load(path)`` reads TOML and ``parse(data)`` validates it as
a registration (seed 000, the default kind) or calibration (seed 001) scenario, raising
``ScenarioError`` with one line per bad field. Each kind's schema and its resolution to SI
specs live in ``scenarios.registration.schema`` and ``scenarios.calibration.schema``."""

from __future__ import annotations

import tomllib
from pathlib import Path

from pydantic import ValidationError

from .calibration.schema import CalibrationScenario
from .errors import ScenarioError
from .registration.schema import Scenario
from .strict import format_errors

KINDS = {"registration": Scenario, "calibration": CalibrationScenario}


def load(path: Path):
    """Read and validate a scenario TOML file (either kind, see ``parse``)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    return parse(data, source=str(path))


def parse(data: dict, source: str = "scenario"):
    """Validate a scenario given as a dict: a ``Scenario`` (registration, the default kind) or,
    with kind = "calibration", a ``CalibrationScenario``; raises ScenarioError with one line
    per problem."""
    kind = data.get("kind", "registration")
    if kind not in KINDS:
        raise ScenarioError(f"{source}: 1 problem(s)\n  kind: expected one of "
                            f"{', '.join(map(repr, KINDS))} (got {kind!r})")
    try:
        return KINDS[kind].model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(format_errors(exc, source)) from None
