"""Which registration method a run uses (``pipeline.method``) and how it is called.

- "icp", "cpd": seed 000's pipeline (``octreg.register``), with the scenario's CC setting;
- an entry point name in the group ``eyesim.methods`` (the baselines shipped with the package
  are registered there: ``o3d_icp``, ``gicp``, ``fpfh_ransac``, ``octreg.baselines``);
- "package.module:function": any importable function.

A plugin is called as ``fn(source, target, params)`` (``octreg.methods``) with the run's
annotated clouds and the scenario's ``pipeline.params``. Every method, built-in or not, runs
under ``pipeline.timeout_s``: past it the run fails with a MethodError. In the main thread
(``eyesim run``, pool workers) a SIGALRM interrupts Python code; it cannot interrupt a long
call into compiled code, which ends first. Elsewhere (a Ray actor's thread) the method runs on
a thread of its own that is abandoned at the deadline.
"""

from __future__ import annotations

import importlib
import json
import signal
import threading
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from importlib.metadata import entry_points

from octreg import MethodError

BUILTIN = ("icp", "cpd")
GROUP = "eyesim.methods"


@dataclass(frozen=True)
class MethodSpec:
    """name: pipeline.method as written; function: the plugin (None: the built-in pipeline);
    params: pipeline.params as sorted JSON; timeout [s]."""

    name: str
    function: Callable | None
    params: str
    timeout: float

    @property
    def arguments(self) -> dict:
        return json.loads(self.params)


def method_spec(name: str, params: dict, timeout: float) -> MethodSpec:
    """The resolved method of a scenario's [pipeline] section."""
    return MethodSpec(name, load_method(name), json.dumps(params, sort_keys=True), timeout)


def installed() -> list[str]:
    """The names in the ``eyesim.methods`` entry-point group, sorted."""
    return sorted({ep.name for ep in entry_points(group=GROUP)})


def valid_names() -> str:
    return ", ".join([*BUILTIN, *installed(), "package.module:function"])


@lru_cache(maxsize=256)
def load_method(name: str) -> Callable | None:
    """The plugin function a method name stands for (None for a built-in); ValueError, with
    the valid choices, when it names nothing callable."""
    if name in BUILTIN:
        return None
    fn = _from_module(name) if ":" in name else _from_entry_point(name)
    if not callable(fn):
        raise ValueError(f"{name!r}: expected a callable, got "
                         f"{type(fn).__name__}")
    return fn


def _from_module(name: str):
    module, _, attr = name.partition(":")
    try:
        obj = importlib.import_module(module)
    except ImportError as exc:
        raise ValueError(f"{name!r}: cannot import {module!r} ({exc}); "
                         f"expected one of {valid_names()}") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"{name!r}: module {module!r} has no {attr!r}")
        obj = getattr(obj, part)
    return obj


def _from_entry_point(name: str):
    found = [ep for ep in entry_points(group=GROUP) if ep.name == name]
    if not found:
        raise ValueError(f"{name!r}: no such method; expected one of "
                         f"{valid_names()}")
    return found[0].load()


def call_with_timeout(work: Callable, timeout: float, name: str):
    """work() under a deadline of ``timeout`` [s]; MethodError past it."""
    if threading.current_thread() is threading.main_thread():
        with _alarm(timeout, name):
            return work()
    return _on_thread(work, timeout, name)


def _late(name: str, timeout: float) -> MethodError:
    return MethodError(f"method {name!r} ran past pipeline.timeout_s = {timeout:g} s")


@contextmanager
def _alarm(timeout: float, name: str):
    def ring(signum, frame):
        raise _late(name, timeout)

    before = signal.signal(signal.SIGALRM, ring)
    signal.setitimer(signal.ITIMER_REAL, timeout)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, before)


def _on_thread(work: Callable, timeout: float, name: str):
    box: dict = {}

    def target():
        try:
            box["value"] = work()
        except BaseException as exc:            # re-raised in the caller's thread
            box["error"] = exc

    thread = threading.Thread(target=target, daemon=True, name=f"method {name}")
    thread.start()
    thread.join(timeout)
    if thread.is_alive():
        raise _late(name, timeout)
    if "error" in box:
        raise box["error"]
    return box["value"]
