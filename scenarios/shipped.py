"""Where the shipped scenario files are (package data under ``scenarios/files/``)."""

from __future__ import annotations

from pathlib import Path

FILES = Path(__file__).parent / "files"
REGISTRATION_FILES = FILES / "registration"
CALIBRATION_FILES = FILES / "calibration"
TARGETING_FILES = FILES / "targeting"
