"""bench/run_all.py on stand-in benches (tiny scripts): the merged table and JSON, --quick and
--out passed on, and a failing, a silent and a hanging bench each a row, not a crash."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"


def _load(name):
    """bench/<name>.py as a module (bench/ on the path, as when run as a script)."""
    if str(BENCH) not in sys.path:
        sys.path.insert(0, str(BENCH))
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCH / f"{name}.py")
    module = sys.modules[spec.name] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


run_all = _load("run_all")
figures = _load("figures")

OK = """import json, sys
argv = sys.argv
rows = [{"bench": "ok", "name": "wall | median", "value": 2.0, "unit": "s",
         "anchor_name": "theirs", "anchor_value": 4.0, "target": "<= 3 s", "ratio": 0.5},
        {"bench": "ok", "name": "quick", "value": float("--quick" in argv), "unit": "",
         "anchor_name": None, "anchor_value": None, "target": "", "ratio": None},
        {"bench": "ok", "name": "out given", "value": float("--out" in argv), "unit": "",
         "anchor_name": None, "anchor_value": None, "target": "", "ratio": None}]
print("table printed as before")
open(argv[argv.index("--json") + 1], "w").write(json.dumps({"figures": rows}))
"""
SCRIPTS = {"ok": OK,
           "fail": "import sys\nprint('Traceback: ValueError: boom', file=sys.stderr)\n"
                   "sys.exit(3)\n",
           "silent": "pass\n",
           "hang": "import time\ntime.sleep(60)\n"}


@pytest.fixture
def benches(tmp_path):
    for name, text in SCRIPTS.items():
        (tmp_path / f"{name}.py").write_text(text)
    return {"ok": run_all.Bench("ok.py", out=True), "fail": run_all.Bench("fail.py"),
            "silent": run_all.Bench("silent.py", quick=False), "hang": run_all.Bench("hang.py")}


def test_merges_rows_and_reports_failures(tmp_path, benches):
    out = tmp_path / "out"
    text = run_all.run_all(list(benches), out, quick=True, timeout=1.5, benches=benches,
                           root=tmp_path, quiet=True)
    assert (out / "bench.md").read_text() == text
    assert text.startswith("# Benchmarks\n\nMachine: ")
    assert "| ok | wall \\| median | 2 s | theirs | 4 s | 0.5 | <= 3 s |" in text
    data = json.loads((out / "bench.json").read_text())
    status = {b["name"]: b["status"] for b in data["benches"]}
    assert status == {"ok": "ok", "fail": "failed (exit code 3)",
                      "silent": "failed (no figures: FileNotFoundError)",
                      "hang": "timed out after 1.5 s"}
    rows = {(f["bench"], f["name"]): f for f in data["figures"]}
    assert rows["ok", "quick"]["value"] == 1.0 and rows["ok", "out given"]["value"] == 1.0
    assert "boom" in rows["fail", "failed (exit code 3)"]["target"]
    assert rows["hang", "timed out after 1.5 s"]["value"] is None
    assert "| fail | failed (exit code 3) | not run |" in text
    assert (out / "ok.log").read_text() == "table printed as before\n"


def test_select_keeps_the_fixed_order():
    assert run_all.select("scale,icp", None) == ["icp", "scale"]
    assert run_all.select(None, "scale,cpd")[:2] == ["icp", "oct"]
    with pytest.raises(ValueError, match="unknown bench nope"):
        run_all.select("nope", None)


def test_figure_json_is_atomic_and_finite(tmp_path):
    f = figures.Figure("b", "n", float("inf"), "s", "a", 2.0, "")
    path = figures.write_json([f, figures.Figure("b", "m", 1.0, "s", "a", 4.0)],
                              tmp_path / "f.json")
    rows = figures.read_json(path)
    assert rows[0]["value"] is None and rows[0]["ratio"] is None
    assert rows[1]["ratio"] == 0.25
    assert [p.name for p in tmp_path.iterdir()] == ["f.json"]
