"""Overrides of a scenario: ``KEY=VALUE`` assignments (``--set``, ``--vary``) with dotted keys
into the scenario and TOML values, applied and validated again as a whole."""

from __future__ import annotations

import tomllib

from .errors import ScenarioError
from .schema import parse


def parse_assignment(text: str, many: bool) -> tuple[str, list]:
    """'a.b=1,2,3' -> ('a.b', [1, 2, 3]) (many) or 'a.b=1' -> ('a.b', [1]); values are TOML
    scalars or arrays, anything else is taken as a string."""
    key, sep, rhs = text.partition("=")
    if not sep or not key.strip() or not rhs.strip():
        raise ScenarioError(f"expected KEY=VALUE{'S' if many else ''} (e.g. "
                            f"calibration.n_points=4,9,20), got {text!r}")
    items = _split(rhs) if many else [rhs]
    return key.strip(), [_value(v.strip()) for v in items]


def _split(rhs: str) -> list[str]:
    """Top-level comma split that keeps [..] arrays whole."""
    out, depth, cur = [], 0, ""
    for ch in rhs:
        depth += (ch == "[") - (ch == "]")
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    return out + [cur]


def _value(text: str):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def with_value(scn, key: str, value):
    """The scenario with ``key`` (dotted) set to ``value``, validated again."""
    return with_values(scn, {key: value})


def with_values(scn, assignments: dict):
    """The scenario with every dotted key of ``assignments`` set, validated once."""
    data = scn.model_dump(mode="json")
    for key, value in assignments.items():
        node, parts = data, key.split(".")
        for p in parts[:-1]:
            if not isinstance(node.get(p), dict):
                sections = sorted(k for k, v in node.items() if isinstance(v, dict))
                raise ScenarioError(f"--vary/--set: expected a section {p!r} in {key!r}; "
                                    f"sections: {sections}")
            node = node[p]
        node[parts[-1]] = value
    changes = ", ".join(f"{k} = {v!r}" for k, v in assignments.items())
    return parse(data, source=f"{scn.name} with {changes}")


def apply_sets(scn, texts: list[str]):
    """The scenario with every --set KEY=VALUE of ``texts`` applied, validated once."""
    pairs = [parse_assignment(text, many=False) for text in texts]
    return with_values(scn, {key: value for key, (value,) in pairs}) if pairs else scn
