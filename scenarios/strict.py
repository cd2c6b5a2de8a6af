"""The base of every scenario section (unknown keys are errors, values frozen) and the one
readable message per bad field that a pydantic error becomes."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, ValidationError


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def format_errors(exc: ValidationError, source: str) -> str:
    """One line per bad field: where, what was expected, what was given."""
    lines = [f"{source}: {exc.error_count()} problem(s)"]
    for err in exc.errors():
        where = ".".join(str(p) for p in err["loc"]) or "(top level)"
        given = err.get("input")
        shown = "" if err["type"] == "missing" else f" (got {given!r})"
        lines.append(f"  {where}: {_expected(err)}{shown}")
    return "\n".join(lines)


def _expected(err: dict) -> str:
    if err["type"] == "extra_forbidden":
        return "unknown key (misspelled?)"
    if err["type"] == "literal_error":
        return "expected one of " + err["ctx"]["expected"]
    return err["msg"]
