"""``fleet aircraft``: the OpenAP aircraft types a scenario can name as ``params = "openap:TYPE"``.

``list`` prints the types; ``show TYPE`` the parameters derived for it (agents.openap_types) at
the altitude span ``--alt-km LOW[,HIGH]`` (default: the type's cruise altitude), as a table
or, with ``--json``, as one JSON object whose keys are exactly the scenario file's aircraft
override keys (``mass_kg``, ``v_max_kmh``, ...), in their units.
"""

from __future__ import annotations

import json

import click

from agents.openap_types import (
    FALLBACK_FIELDS,
    FALLBACK_NAME,
    AircraftTypeError,
    available_types,
    describe,
    type_code,
    type_params,
)
from fleet.terminal import fail

# override key -> unit shown in the table
_UNITS = {
    "mass_kg": "kg",
    "wing_area_m2": "m^2",
    "eta_kg_per_ns": "kg/(N s)",
    "cd0": "",
    "cd2": "",
    "cd": "",
    "cl": "",
    "b1": "1/rad",
    "b2": "1/rad^2",
    "a": "1/rad",
    "v_min_kmh": "km/h",
    "v_max_kmh": "km/h",
    "a_l_fts2": "ft/s^2",
    "a_n_fts2": "ft/s^2",
    "thrust_min_kn": "kN",
    "thrust_max_kn": "kN",
    "phi_max_deg": "deg",
    "gamma_min_deg": "deg",
    "gamma_max_deg": "deg",
}


@click.group("aircraft")
def aircraft() -> None:
    """OpenAP aircraft types (params = "openap:TYPE" in a scenario)."""


@aircraft.command("list")
def aircraft_list() -> None:
    """List the OpenAP types with every value the mapping needs."""
    for code in available_types():
        d = describe(code)
        click.echo(f"{code:<5} {d['name']:<24} MTOW {d['mtow_kg'] / 1e3:6.1f} t  {d['engine']}")


@aircraft.command("show")
@click.argument("type_name", metavar="TYPE")
@click.option(
    "--alt-km",
    "alt_km",
    help="Altitude span flown [km]: LOW[,HIGH] (default: the type's cruise altitude).",
)
@click.option("--json", "json_out", is_flag=True, help="Print the override keys as JSON.")
def aircraft_show(type_name: str, alt_km: str | None, json_out: bool) -> None:
    """The parameters of TYPE (agents/openap_types.py gives the mapping)."""
    from fleet.scenario.files import override_field, override_values

    try:
        code = type_code(type_name)
        d = describe(code)
        if alt_km is None:
            lo = hi = d["cruise_altitude_m"]
        else:
            try:
                vals = [float(v) * 1e3 for v in alt_km.split(",")]
            except ValueError:
                vals = []
            if len(vals) not in (1, 2):
                fail(f"--alt-km: expected LOW[,HIGH] in km, got {alt_km!r}")
            lo, hi = vals[0], vals[-1]
        p = type_params(code, "complex", lo, hi)
    except AircraftTypeError as e:
        fail(str(e))
    values = override_values(p)
    if json_out:
        click.echo(json.dumps(values, indent=2))
        return
    click.echo(
        f"openap:{code}  {d['name']}, {d['engine']}, MTOW {d['mtow_kg'] / 1e3:g} t, "
        f"at {lo / 1e3:g}" + (f"-{hi / 1e3:g} km" if hi > lo else " km")
    )
    for key, value in values.items():
        fallback = override_field(key) in FALLBACK_FIELDS
        source = f"thesis preset {FALLBACK_NAME}" if fallback else "OpenAP"
        click.echo(f"  {key:<14} {value:>12.6g} {_UNITS[key]:<9} {source}")
