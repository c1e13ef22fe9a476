"""Files the batch tests write: the seed problem with a short time-domain horizon (fast certificates)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def short_seed_problem(horizon_s: float = 2.0) -> str:
    """problems/dc_motor_table1.toml with ``[evaluation] horizon_s`` set (2 s: each certificate is cheap)."""
    return (ROOT / "problems" / "dc_motor_table1.toml").read_text() + f"\n[evaluation]\nhorizon_s = {horizon_s!r}\n"
