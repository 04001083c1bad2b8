"""The scenario programs of Chapter 5, one table: each program's name (the scenario key
``controller.program``), its variables per horizon step zeta (u: 3, plus its bounds: 3
component-wise, 1 for the 2-norm), and whether it is a 2-norm, a multi-chance or a wind-blind
program. The scenario schema, the agent and the scenario counts read it."""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass


@dataclass(frozen=True)
class Program:
    name: str
    zeta: int  # decision variables per step: (5.18)/(5.21) and the d of (5.15) per step
    two_norm: bool  # (5.14)/(5.20), else component-wise (5.25)/(5.27)
    multi_chance: bool  # N scenarios for step 1, N' for the others: (5.20)/(5.27)
    _: KW_ONLY
    uses_wind: bool = True  # "no-wind": the MPC ignores the wind (Sim 3)

    @property
    def bound_columns(self) -> int:
        """Columns of h per step: 1 (a squared distance) or 3 (L, l, v)."""
        return 1 if self.two_norm else 3


PROGRAMS: dict[str, Program] = {
    p.name: p
    for p in (
        Program("two-norm", 4, two_norm=True, multi_chance=False),
        Program("componentwise", 6, two_norm=False, multi_chance=False),
        Program("multi-chance", 4, two_norm=True, multi_chance=True),
        Program("componentwise-multi-chance", 6, two_norm=False, multi_chance=True),
        Program("no-wind", 6, two_norm=False, multi_chance=False, uses_wind=False),
    )
}
PROGRAM_NAMES = tuple(PROGRAMS)


def program(name: str) -> Program:
    """The program called ``name``; ValueError naming the known ones otherwise."""
    try:
        return PROGRAMS[name]
    except KeyError:
        raise ValueError(f"unknown program {name!r} (known: {', '.join(PROGRAM_NAMES)})") from None


__all__ = ["PROGRAMS", "PROGRAM_NAMES", "Program", "program"]
