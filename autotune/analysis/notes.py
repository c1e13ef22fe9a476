"""Wording shared by the analyses' notes: frequencies, and a mode C and G cancel at s = 0."""

from __future__ import annotations


def format_w(w) -> str:
    """``"2"`` or ``"1, 3"``: frequencies for a note, 6 significant digits."""
    return ", ".join(f"{float(v):.6g}" for v in w)


def hidden_mode_note(order: float) -> str:
    """The note for a factor ``s^order`` cancelled between C and G (see the module docstring)."""
    return (f"C and G cancel s^{order:g} at s = 0 (a pole of one against a zero of the other, e.g. the integral "
            "action against a plant zero at the origin): the cancelled mode stays in the loop, so C/(1 + L) or "
            f"G/(1 + L) keeps s^-{order:g} and the control signal (or, for a load, the output) grows like t^"
            f"{order:g} under a step; not internally stable for any gains")
