"""A scenario resolves to SI specs in one place: every leaf key of the shipped scenarios has an
effect on them, and the acquisition caches (keyed by those specs) never return a product made
for other settings."""

import typing
from types import SimpleNamespace

import numpy as np
import pytest

from scenarios.calibration.specs import resolve as resolve_calibration
from scenarios.errors import ScenarioError
from scenarios.overrides import with_value
from scenarios.registration import acquire
from scenarios.registration.demo import DEMO_PIPELINE
from scenarios.registration.specs import resolve as resolve_registration
from scenarios.schema import load
from scenarios.shipped import CALIBRATION_FILES, REGISTRATION_FILES, TARGETING_FILES
from scenarios.targeting.specs import resolve as resolve_targeting_section


def resolve_targeting(scn):
    return resolve_registration(scn), resolve_targeting_section(scn)


SHIPPED = {"registration": (REGISTRATION_FILES / "model_eye_T2_S3.toml", resolve_registration),
           "calibration": (CALIBRATION_FILES / "subretinal.toml", resolve_calibration),
           "targeting": (TARGETING_FILES / "model_eye.toml", resolve_targeting)}


def leaves(data: dict, prefix: str = ""):
    """(dotted key, value) of every leaf of a dumped scenario (defaults included)."""
    for key, value in data.items():
        if isinstance(value, dict):
            yield from leaves(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def annotation(model, key: str):
    for part in key.split(".")[:-1]:
        model = model.model_fields[part].annotation
    return model.model_fields[key.split(".")[-1]].annotation


def literals(tp) -> list:
    if typing.get_origin(tp) is typing.Literal:
        return list(typing.get_args(tp))
    return [v for arg in typing.get_args(tp) for v in literals(arg)]


def candidates(value, tp) -> list:
    """Other values for a leaf, most natural first."""
    choices = [c for c in literals(tp) if c != value]
    if isinstance(value, bool):
        return [not value]
    if isinstance(value, list):
        if value and isinstance(value[0], dict):            # tables: fewer of them
            return [value[:1], value[1:]]
        if value and isinstance(value[0], str):
            return [[c for c in choices[:1]] or value[:1]] + [value[:1]]
        return [[value[0] + 2, *value[1:]]]
    if isinstance(value, str):
        return choices or [value + " changed"]
    if isinstance(value, int):
        return [value + 1, value - 1]
    if isinstance(value, float):
        return [v for v in (value * 1.5, value * 0.5, value + 1.0, 0.1) if v != value]
    # None: an optional (world's) value, or an optional vector (eye.semi_axes_mm)
    return choices + [True, False, 1.0, 1, 20.0, [10.0, 9.8, 9.6]]


def perturbations(scn, key: str, value, resolve=None, required: bool = True) -> list:
    """The scenario with ``key`` set to each other value the schema (and ``resolve``, if
    given) takes; at least one if ``required``."""
    out = []
    for other in candidates(value, annotation(type(scn), key)):
        try:
            changed = with_value(scn, key, other)
            if resolve is not None:
                resolve(changed)
            out.append(changed)
        except (ScenarioError, ValueError):
            continue
    assert out or not required, f"no valid other value for {key} = {value!r}"
    return out


@pytest.mark.parametrize("kind", sorted(SHIPPED))
def test_every_leaf_key_changes_the_resolved_specs(kind):
    """Every key changes the resolved specs of a shipped file of its kind (registration: of
    the open-sky model eye or the closed-sky porcine eye; a closed-sky key acts in the
    latter; targeting: its own section's keys)."""
    path, resolve = SHIPPED[kind]
    paths = [path] + ([REGISTRATION_FILES / "porcine_T1_S1.toml"] if kind == "registration"
                      else [])
    dead = None
    for p in paths:
        scn = load(p)
        base = resolve(scn)
        # a targeting file's registration keys are the registration kind's
        keys = [(k, v) for k, v in leaves(scn.model_dump(mode="json")) if k != "kind"
                and (kind != "targeting" or k.startswith("targeting."))]
        assert len(keys) > (8 if kind == "targeting" else 15)
        here = {k for k, v in keys if all(_resolves_to(resolve, other, base)
                                          for other in perturbations(scn, k, v))}
        dead = here if dead is None else dead & here
    assert sorted(dead) == []


def _resolves_to(resolve, scn, base) -> bool:
    """Whether scn resolves to base (a value the schema takes but a library refuses counts as
    a change: it reaches the library)."""
    try:
        return resolve(scn) == base
    except (ScenarioError, ValueError):
        return False


# --- caches: a product from a shared Acquirer equals a fresh Acquirer's ----------------------

def _fake_sim(monkeypatch):
    """Cheap stand-ins for the simulator whose products fingerprint all of their inputs."""
    fp = lambda *a, **k: repr((a, sorted(k.items())))            # noqa: E731

    def build_scene(*a, **k):
        return SimpleNamespace(fp=fp("scene", *a, **k), T_world_eye=np.eye(4), eye=a[0],
                               model=None, data=None, rig=None,
                               mobile="mobile eye" if k.get("mount") else None)

    def render_cscan(physics, scanner, rng, anterior=None, **eye):
        return SimpleNamespace(fp=fp("cscan", scanner, anterior, rng.random()),
                               volume=None, voxel_size=np.ones(3))

    def scan(scene, pattern, rng, **k):
        sel = lambda mask: SimpleNamespace(fp=fp(made.fp, "select", mask))   # noqa: E731
        made = SimpleNamespace(fp=fp("scan", scene.fp, pattern.name, pattern.spacing,
                                     rng.random(), **k), select=sel)
        return made

    monkeypatch.setattr(acquire, "build_scene", build_scene)
    monkeypatch.setattr(acquire, "build_eye_scene", lambda *a, **k: fp("eye scene", *a, **k))
    monkeypatch.setattr(acquire, "draw_robot_error", lambda error, rig, rng: fp("robot", error))
    monkeypatch.setattr(acquire, "scanner_for_eye", lambda *a, **k: fp("scanner", *a, **k))
    monkeypatch.setattr(acquire, "render_cscan", render_cscan)
    monkeypatch.setattr(acquire, "cscan_surface", lambda *a: np.zeros((1, 3)))
    monkeypatch.setattr(acquire, "scan", scan)
    monkeypatch.setattr(acquire, "_cloud", lambda s: s.fp)


def _products(acq, specs) -> tuple:
    return (acq.scene(specs).fp, acq.oct(specs).cscan.fp, acq.iioct(specs), acq.dense_grid(specs))


def test_a_cached_stage_never_returns_a_product_of_other_settings(monkeypatch):
    """Over the open-sky model eye, then the closed-sky porcine eye for the keys valid there
    only (the RCM offset)."""
    _fake_sim(monkeypatch)
    stale, checked = [], set()
    for path in (SHIPPED["registration"][0], REGISTRATION_FILES / "porcine_T1_S1.toml"):
        scn = load(path)
        shared = acquire.Acquirer()
        _products(shared, resolve_registration(scn))
        for key, value in leaves(scn.model_dump(mode="json")):
            if key == "kind" or key in checked:         # the porcine pass: what is left
                continue
            changed = perturbations(scn, key, value, resolve_registration, required=False)
            if not changed:
                continue
            checked.add(key)
            specs = resolve_registration(changed[0])
            if _products(shared, specs) != _products(acquire.Acquirer(), specs):
                stale.append(key)
    assert stale == []
    assert {"robot.rcm_offset_mm", "eye.heartbeat_um", "robot.mode"} <= checked


def test_the_fake_simulator_sees_the_settings(monkeypatch):
    """The check above can fail: the products do depend on the keys the stages use."""
    _fake_sim(monkeypatch)
    scn = load(SHIPPED["registration"][0])
    before = _products(acquire.Acquirer(), resolve_registration(scn))
    for key, value in [("oct.grid", [512, 128]), ("seed", 0), ("eye.closed_sky", False),
                       ("oct.field_mm", None),
                       ("iioct.distance_noise_um", 5.0), ("trajectory.standoff_mm", 3.0)]:
        after = _products(acquire.Acquirer(),
                          resolve_registration(perturbations(scn, key, value)[0]))
        assert after != before, key


def test_the_demo_runs_the_scenarios_default_pipeline():
    """``eyesim demo`` takes the schema's pipeline defaults, not octreg's library defaults."""
    shipped = resolve_registration(load(SHIPPED["registration"][0])).pipeline
    assert DEMO_PIPELINE[shipped.curvature_correction] == shipped
    assert DEMO_PIPELINE[False].icp.coarse_distance == shipped.icp.coarse_distance
