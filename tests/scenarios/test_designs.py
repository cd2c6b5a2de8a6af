"""``eyesim trajectories``: the designs over seeds, acquisition time against true TRE."""

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from scenarios import cli
from scenarios.errors import ConfigurationError
from scenarios.registration.designs import DEFAULT_DESIGNS, parse_designs


def test_designs_parse_and_bad_ones_are_refused():
    assert parse_designs("T1:S1, my/path.csv:S3") == [("T1", "S1"), ("my/path.csv", "S3")]
    for bad in ("T1", "T1:S4", "T1:S1,T1:S1", ""):
        with pytest.raises(ConfigurationError, match="--designs"):
            parse_designs(bad)
    assert cli.DESIGNS == DEFAULT_DESIGNS


@pytest.mark.slow
def test_the_command_writes_the_trade_off(tmp_path: Path):
    out = subprocess.run(
        [sys.executable, "-c", "from scenarios.cli import main; main()", "trajectories",
         "--designs", "T3:S3,R1:S3", "--seeds", "1", "--workers", "1", "--out",
         str(tmp_path / "d"), "--set", 'world="ideal"', "--set", "oct.grid=[256, 64]"],
        capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    with open(tmp_path / "d" / "designs.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert sorted(r["design"] for r in rows) == ["R1 S3", "T3 S3"]
    assert all(float(r["acquisition_time_s"]) < 16.0 and float(r["tre_um"]) > 0 for r in rows)
    report = (tmp_path / "d" / "designs.md").read_text()
    assert "| T3 S3 | 1 |" in report
    assert (tmp_path / "d" / "designs.png").read_bytes()[:4] == b"\x89PNG"
