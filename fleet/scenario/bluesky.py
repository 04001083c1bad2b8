"""A scenario as a BlueSky scenario (.scn) (`fleet scenario export-bluesky`): the same traffic,
to fly in BlueSky and compare.

Each line is ``HH:MM:SS.ss>COMMAND args`` (BlueSky's scenario format; the time is BlueSky's
simulation time, our scenario time t). Per aircraft, at its first TW time:

* ``CRE acid type lat lon hdg alt spd``: at its initial position; the heading is the true
  heading (deg from the local north at that latitude/longitude, comms.geodetic's
  ``true_azimuth_deg``) of its initial air velocity; the altitude [ft]; the CAS [kt] of its
  planned airspeed at TW 1;
* per TW after the first (and TW 1 too if the aircraft does not start on it):
  ``DEFWPT name lat lon FIX`` then ``ADDWPT acid name alt spd``: the TW centre, its altitude
  [ft] and the CAS [kt] of the planned airspeed there;
* ``RTA acid name HH:MM:SS.ss``: the TW time as a required time of arrival (BlueSky's RTA
  takes a waypoint of the aircraft's route by name and a time of its simulation clock);
* ``LNAV acid ON``, ``VNAV acid ON``.

The planned airspeed at a TW is the TAS |v - w|: v the Chapter 4 reference's (ground)
velocity there (fleet plan's), w the scenario's forecast wind at its position and time (the
agents' forecast, fleet.world.wind.build.agent_forecast: the synthetic jet or the GRIB2
files, without the stochastic part; none for the "calm" preset). The initial air velocity is
the initial velocity as given (``velocity_frame = "air"``) or, for ``"ground"``, minus the
forecast wind at the initial position at the first TW time. Latitude/longitude by
comms.geodetic (the flat-earth ENU frame of the scenario origin), altitudes above mean sea
level = origin altitude + z. CAS from TAS in the ISA by OpenAP's aero module (the
compressible Pitot relations). No WIND commands are written: BlueSky flies in calm air unless
told, where these airspeeds give other ground speeds than planned (its RTAs make up the
time). The callsign is the aircraft id upper-cased without the characters other than letters
and digits (BlueSky upper-cases its commands); the type is the ICAO code of the params (thesis
presets: A332, the aircraft whose drag polar they use; "openap:<TYPE>": TYPE). Fields with no
BlueSky equivalent are listed in docs/fleet.md ("BlueSky interchange").
"""

from __future__ import annotations

import re

import numpy as np

from agents.trajectory import PlanError
from agents.units import M_PER_FT, MS_PER_KT
from comms.geodetic import enu_to_geodetic, true_azimuth_deg
from fleet.scenario.files import AircraftConfig, Scenario
from fleet.scenario.planning import plan_aircraft
from fleet.world.airspeed import planned_air_velocity
from fleet.world.wind.build import agent_forecast
from fleet.world.wind.forecast import Forecast

PRESET_TYPES = {"thesis-sim1": "A332", "thesis-sim2": "A332"}  # agents.params: A330-200 polar
ON_TW_M = 1.0  # an aircraft starting closer than this to TW 1 is created on it


def tas_to_cas(tas_ms: np.ndarray, z_m: np.ndarray) -> np.ndarray:
    """Calibrated airspeed [m/s] of true airspeeds at altitudes z [m] in the ISA: OpenAP's
    conversion (openap.aero, the compressible Pitot relations, as BlueSky's aero module)."""
    from openap import aero  # deferred: openap imports pandas-heavy models (~2 s)

    return np.asarray(aero.tas2cas(np.asarray(tas_ms, float), np.asarray(z_m, float)), float)


def callsign(aircraft_id: str) -> str:
    """The BlueSky callsign of an aircraft id: upper case, letters and digits only."""
    return re.sub(r"[^A-Z0-9]", "", aircraft_id.upper())


def type_code(ac: AircraftConfig) -> str:
    """The ICAO type code BlueSky gets for the aircraft's params."""
    name = ac.params_preset
    if name.lower().startswith("openap:"):
        return name.split(":", 1)[1].upper()
    return PRESET_TYPES.get(name, "A332")


def clock(t_s: float) -> str:
    """BlueSky's HH:MM:SS.ss of a time [s] >= 0."""
    cs = int(round(t_s * 100.0))
    h, rest = divmod(cs, 360_000)
    m, rest = divmod(rest, 6000)
    s, c = divmod(rest, 100)
    return f"{h:02d}:{m:02d}:{s:02d}.{c:02d}"


class ExportError(ValueError):
    """A scenario that cannot be written as BlueSky's: its key and the reason."""

    def __init__(self, key: str, reason: str) -> None:
        super().__init__(key, reason)
        self.key, self.reason = key, reason

    def __str__(self) -> str:
        return f"{self.key}: {self.reason}"


def air_velocity(ac: AircraftConfig, forecast: Forecast | None, times: np.ndarray) -> np.ndarray:
    """The planned air velocity (n, 3) [m/s] at the TW times ``times``: the Chapter 4
    reference's (ground) velocity minus the forecast wind at its position and time (the wind
    the plan is flown in as far as an agent knows; None: calm)."""
    return planned_air_velocity(plan_aircraft(ac), forecast, times)


def initial_air_velocity(ac: AircraftConfig, forecast: Forecast | None) -> np.ndarray:
    """The aircraft's initial air velocity (3,) [m/s]: as given (``velocity_frame = "air"``),
    or the given ground velocity minus the forecast wind at the initial position at the first
    TW time (``"ground"``; the world subtracts the truth wind, which adds the stochastic part)."""
    v = np.array(ac.initial.velocity_ms, dtype=float)
    if ac.initial.frame == "air" or forecast is None:
        return v
    pos = np.array([ac.initial.position_m], dtype=float)
    return v - forecast.sample_along(pos, np.array([ac.tws[0].t_s]))[0]


def _aircraft_lines(
    ac: AircraftConfig, acid: str, origin: tuple[float, float, float], fc: Forecast | None
) -> list:
    tws = list(ac.tws)
    times = np.array([w.t_s for w in tws])
    tas = np.linalg.norm(air_velocity(ac, fc, times), axis=1)
    z = np.array([w.z_m for w in tws]) + origin[2]
    cas_kt = tas_to_cas(tas, z) / MS_PER_KT
    lat, lon, _ = enu_to_geodetic(np.array([w.position for w in tws]), origin)
    start = np.array(ac.initial.position_m)
    la0, lo0, al0 = enu_to_geodetic(start[None], origin)
    hdg = float(true_azimuth_deg(start, initial_air_velocity(ac, fc), origin)[0])
    at = clock(tws[0].t_s)
    out = [
        f"{at}>CRE {acid} {type_code(ac)} {la0[0]:.7f} {lo0[0]:.7f} {hdg:.2f} "
        f"{al0[0] / M_PER_FT:.1f} {cas_kt[0]:.1f}"
    ]
    first = 0 if np.linalg.norm(start - tws[0].position) > ON_TW_M else 1
    for j in range(first, len(tws)):
        wp = f"{acid}TW{j + 1}"
        out += [
            f"{at}>DEFWPT {wp} {lat[j]:.7f} {lon[j]:.7f} FIX",
            f"{at}>ADDWPT {acid} {wp} {z[j] / M_PER_FT:.1f} {cas_kt[j]:.1f}",
        ]
    for j in range(first, len(tws)):
        out.append(f"{at}>RTA {acid} {acid}TW{j + 1} {clock(tws[j].t_s)}")
    out += [f"{at}>LNAV {acid} ON", f"{at}>VNAV {acid} ON"]
    return out


def to_bluesky(sc: Scenario) -> str:
    """The .scn text of the scenario's traffic. Raises ExportError for two aircraft of the same
    callsign, or for an aircraft whose TWs cannot be planned (fleet plan's planner)."""
    origin = (sc.origin.lat_deg, sc.origin.lon_deg, sc.origin.alt_m)
    fc = agent_forecast(sc)
    seen: dict[str, int] = {}
    timed: list[tuple[float, str]] = []
    lines = [
        f"# {sc.name}: from `fleet scenario export-bluesky {sc.source}`",
        "# altitudes ft above mean sea level; speeds CAS kt (ISA) of the planned airspeed (the",
        "# planned ground velocity minus the scenario's forecast wind); CRE heading deg true at",
        "# the aircraft's position, of its initial air velocity; one RTA per TW (its time); no",
        "# WIND commands: TW tolerances, the wind and the MPC have no BlueSky equivalent",
    ]
    for k, ac in enumerate(sc.aircraft):
        acid = callsign(ac.id)
        if not acid:
            raise ExportError(f"aircraft[{k}].id", f"{ac.id!r} has no letter or digit")
        if acid in seen:
            raise ExportError(
                f"aircraft[{k}].id",
                f"{ac.id!r} and aircraft[{seen[acid]}].id have the same BlueSky callsign {acid}",
            )
        seen[acid] = k
        try:
            made = _aircraft_lines(ac, acid, origin, fc)
        except PlanError as exc:
            raise ExportError(f"aircraft[{k}].tws", f"no feasible plan: {exc}") from None
        timed += [(ac.tws[0].t_s, line) for line in made]
    timed.sort(key=lambda tl: tl[0])  # stable: each aircraft's lines stay in order
    return "\n".join(lines + [line for _, line in timed]) + "\n"


__all__ = [
    "ExportError",
    "air_velocity",
    "callsign",
    "clock",
    "initial_air_velocity",
    "tas_to_cas",
    "to_bluesky",
    "type_code",
]
