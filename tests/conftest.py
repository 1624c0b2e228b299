"""Shared test configuration.

``INS_SIM_FULL=1`` runs the slow statistical and long-duration checks at full size; by default
they run in a reduced form that still fails when the property is wrong (each test says how it
is reduced). Test modules read the switch as ``from conftest import FULL``.
"""

from __future__ import annotations

import os

FULL = os.environ.get("INS_SIM_FULL") == "1"


def pytest_report_header(config) -> str:
    return f"INS_SIM_FULL={int(FULL)}: slow checks at {'full' if FULL else 'reduced'} size"
