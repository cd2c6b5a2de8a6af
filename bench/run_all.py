"""Every benchmark in one run, one table: each bench in its own process (this interpreter, the
repository root as working directory), in a fixed order, its figures written with ``--json``
and merged into one Markdown table (bench | figure | value | anchor | anchor value | ratio |
target) and one JSON file, the machine line (CPU, cores, date, load average) on top. ICP
beside open3d with the paper's parameters, CPD beside the exact dense algorithm, pycpd and
probreg, the C-scan with every effect on beside off, ray casting beside open3d's Embree, the
iiOCT and motion walls beside their targets, the calibration volume beside 3 s, the realistic
sweep beside the ideal, and the sweep at 1 and 2 workers on the pool and on Ray: each anchor
is measured in the same run as its figure.

    .venv/bin/python bench/run_all.py [--out runs/bench] [--only icp,cpd] [--skip scale]
                                      [--quick] [--timeout 3600]

Writes OUT/bench.md and OUT/bench.json (atomically), each bench's output in OUT/<bench>.log
and OUT/<bench>.err, the sweeps' run folders in OUT/<bench>_runs; prints the Markdown at the
end. --quick passes --quick to every bench that has a quick mode (fewer repeats, a smaller
plan: for trying the code path, its targets not all applying). A bench that fails or runs
past --timeout seconds (its process group is ended) is a row saying so, with the tail of its
stderr. The machine is shared: the load average is read at the start and the end.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from figures import Figure, as_dict, machine, read_json, write_json, write_text  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Bench:
    """A benchmark script: its path (from the repository root), whether it takes --quick and
    --out (a folder for its run folders)."""

    script: str
    quick: bool = True
    out: bool = False


BENCHES = {
    "icp": Bench("bench/bench_icp.py"),
    "cpd": Bench("bench/bench_cpd.py"),
    "oct": Bench("bench/bench_oct.py"),
    "iioct": Bench("bench/bench_iioct.py"),
    "motion": Bench("bench/bench_motion.py"),
    "calibration": Bench("bench/bench_calibration_oct.py"),
    "sweep": Bench("bench/bench_sweep.py", out=True),
    "scale": Bench("bench/bench_scale.py", out=True),
}
COLUMNS = ("bench", "figure", "value", "anchor", "anchor value", "ratio", "target")


@dataclass(frozen=True)
class Outcome:
    """One bench's run: its status ("ok", "failed (exit code N)", "timed out after T s"),
    wall [s], figures (dicts as figures.as_dict gives) and the tail of its stderr."""

    name: str
    status: str
    wall: float
    figures: list
    stderr_tail: str = ""


def run_bench(name: str, bench: Bench, out: Path, quick: bool, timeout: float,
              root: Path = ROOT, quiet: bool = False) -> Outcome:
    """Run one bench in its own process group, its stdout to OUT/<name>.log (and to ours
    unless ``quiet``), its stderr to OUT/<name>.err; end the group after ``timeout`` s."""
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        result = Path(tmp) / f"{name}.json"
        cmd = [sys.executable, str(root / bench.script), "--json", str(result)]
        cmd += ["--quick"] if quick and bench.quick else []
        cmd += ["--out", str(out / f"{name}_runs")] if bench.out else []
        with open(out / f"{name}.log", "w") as log, open(out / f"{name}.err", "w+") as err:
            t0 = time.perf_counter()
            proc = subprocess.Popen(cmd, cwd=root, stdout=subprocess.PIPE, stderr=err, text=True,
                                    start_new_session=True)
            tee = threading.Thread(target=_tee, args=(proc.stdout, log, quiet), daemon=True)
            tee.start()
            try:
                code = proc.wait(timeout=timeout)
                status = "ok" if code == 0 else f"failed (exit code {code})"
            except subprocess.TimeoutExpired:
                _end_group(proc)
                status = f"timed out after {timeout:g} s"
            wall = time.perf_counter() - t0
            tee.join(timeout=5)
            err.seek(0)
            tail = _tail(err.read())
        if status == "ok":
            try:
                return Outcome(name, status, wall, read_json(result), tail)
            except (OSError, ValueError, KeyError) as exc:
                status = f"failed (no figures: {type(exc).__name__})"
    return Outcome(name, status, wall, [as_dict(Figure(name, status, None, "",
                                                       target=tail))], tail)


def _tee(stream, log, quiet: bool) -> None:
    for line in stream:
        log.write(line)
        log.flush()
        if not quiet:
            sys.stdout.write(line)
            sys.stdout.flush()


def _end_group(proc: subprocess.Popen) -> None:
    """SIGTERM to the bench's process group (the bench and the workers it started), then,
    10 s later, SIGKILL to what is left of it."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:                   # the group is gone
        pass
    proc.wait()


def _tail(text: str, lines: int = 4, chars: int = 400) -> str:
    """The last non-empty lines of ``text`` on one line, at most ``chars`` long."""
    kept = [x.strip() for x in text.splitlines() if x.strip()][-lines:]
    joined = " / ".join(kept)
    return joined if len(joined) <= chars else "..." + joined[-chars:]


def _num(v) -> str:
    if v is None:
        return ""
    return f"{v:.0f}" if abs(v) >= 1e4 else f"{v:.4g}"


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def markdown(outcomes: list[Outcome], header: str) -> str:
    """The merged table, the machine line on top, each bench's status and wall below."""
    lines = [f"# Benchmarks\n\n{header}\n", "| " + " | ".join(COLUMNS) + " |",
             "|---|---|---:|---|---:|---:|---|"]
    for o in outcomes:
        for f in o.figures:
            unit = f" {f['unit']}" if f.get("unit") else ""
            value = "not run" if f["value"] is None else _num(f["value"]) + unit
            anchor_value = "" if f["anchor_value"] is None else _num(f["anchor_value"]) + unit
            cells = (f["bench"], f["name"], value, f["anchor_name"] or "", anchor_value,
                     "" if f.get("ratio") is None else f"{f['ratio']:.3g}", f["target"])
            lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    lines.append("\n" + "; ".join(f"{o.name}: {o.status}, {o.wall:.0f} s" for o in outcomes))
    return "\n".join(lines) + "\n"


def run_all(names: list[str], out: Path, quick: bool, timeout: float,
            benches: dict = BENCHES, root: Path = ROOT, quiet: bool = False) -> str:
    """Run ``names`` in order; write OUT/bench.md and OUT/bench.json; the Markdown."""
    out.mkdir(parents=True, exist_ok=True)
    start = machine()
    outcomes = []
    for name in names:
        if not quiet:
            print(f"\n== {name}: {benches[name].script}", flush=True)
        o = run_bench(name, benches[name], out, quick, timeout, root, quiet)
        outcomes.append(o)
        if not quiet:
            print(f"== {name}: {o.status}, {o.wall:.1f} s, {len(o.figures)} figures",
                  flush=True)
    end_load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    header = f"Machine: {start}; at the end {end_load}." + (" Quick modes." if quick else "")
    text = markdown(outcomes, header)
    write_text(out / "bench.md", text)
    write_json([f for o in outcomes for f in o.figures], out / "bench.json", extra={
        "machine": start, "load_average_end": end_load, "quick": quick,
        "benches": [{"name": o.name, "status": o.status, "wall_s": o.wall,
                     "stderr_tail": o.stderr_tail} for o in outcomes]})
    return text


def select(only: str | None, skip: str | None, benches: dict = BENCHES) -> list[str]:
    """The benches to run, in the fixed order; ValueError on an unknown name."""
    def names(text):
        items = [x.strip() for x in (text or "").split(",") if x.strip()]
        bad = [x for x in items if x not in benches]
        if bad:
            raise ValueError(f"unknown bench {', '.join(bad)}; expected some of "
                             f"{', '.join(benches)}")
        return items
    chosen, skipped = names(only), names(skip)
    return [n for n in benches if (not chosen or n in chosen) and n not in skipped]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/bench"))
    parser.add_argument("--only", default=None, help=f"comma-separated, of {', '.join(BENCHES)}")
    parser.add_argument("--skip", default=None, help="comma-separated benches to leave out")
    parser.add_argument("--quick", action="store_true", help="each bench's quick mode")
    parser.add_argument("--timeout", type=float, default=3600.0, help="seconds per bench")
    args = parser.parse_args()
    try:
        names = select(args.only, args.skip)
    except ValueError as exc:
        parser.error(str(exc))
    if not names:
        parser.error("--only/--skip: no bench left to run")
    out = args.out.resolve()
    text = run_all(names, out, args.quick, args.timeout)
    print("\n" + text)
    print(f"wrote {out / 'bench.md'} and {out / 'bench.json'}")


if __name__ == "__main__":
    main()
