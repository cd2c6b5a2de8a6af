"""The base of every scenario section (unknown keys are errors, values frozen) and the one
readable message per bad field that a pydantic error becomes."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, ValidationError


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


# numpy's SeedSequence takes any integer >= 0; 64 bits is plenty and keeps it an int64
Seed = Annotated[int, Field(ge=0, le=2**63 - 1)]
Name = Annotated[str, Field(min_length=1, max_length=200)]


def count(low: int, high: int):
    """An int type bounded to [low, high] (grid sizes, iteration and point counts)."""
    return Annotated[int, Field(ge=low, le=high)]


def format_errors(exc: ValidationError, source: str) -> str:
    """One line per bad field: where, what was expected, what was given."""
    lines = [f"{source}: {exc.error_count()} problem(s)"]
    for err in exc.errors():
        where = ".".join(str(p) for p in err["loc"]) or "(top level)"
        given = err.get("input")
        # a whole section (a check across its keys) is not repeated back
        shown = "" if err["type"] == "missing" or isinstance(given, dict) else \
            f" (got {given!r})"
        lines.append(f"  {where}: {_expected(err)}{shown}")
    return "\n".join(lines)


def _expected(err: dict) -> str:
    if err["type"] == "extra_forbidden":
        return "unknown key (misspelled?)"
    if err["type"] == "literal_error":
        return "expected one of " + err["ctx"]["expected"]
    return err["msg"]
