"""`fleet scenario from-tracks` and `fleet scenario export-bluesky`: recorded traffic in, BlueSky
scenarios out (fleet.scenario.tracks, fleet.scenario.bluesky); registered on the ``scenario``
group by fleet.cli.

Bad input (an unreadable or malformed track table, a missing column, a bad value, a scenario
file that does not validate, nothing that can be flown) is one stderr line and exit status 2.
"""

from __future__ import annotations

from pathlib import Path

import click

from fleet.scenario import ScenarioError, load_scenario, resolve_scenario_path
from fleet.terminal import fail, progress


def _writable(path: str, option: str) -> None:
    parent = Path(path).resolve().parent
    if not parent.is_dir():
        raise click.BadParameter(f"directory {str(parent)!r} does not exist", param_hint=option)


def _origin(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        lat, lon = (float(v) for v in text.split(","))
    except ValueError:
        raise click.BadParameter(
            f"expected LAT,LON in degrees, got {text!r}", param_hint="--origin"
        ) from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise click.BadParameter(
            f"latitude must be in [-90, 90] and longitude in [-180, 180] deg, got {text!r}",
            param_hint="--origin",
        )
    return lat, lon


def _start_utc(text: str | None) -> float | None:
    """ISO 8601 (no zone: UTC) -> Unix seconds."""
    if text is None:
        return None
    import datetime as dt

    try:
        when = dt.datetime.fromisoformat(text.strip())
    except ValueError:
        raise click.BadParameter(
            f"expected an ISO 8601 time such as 2026-03-01T12:00:00Z, got {text!r}",
            param_hint="--start-utc",
        ) from None
    if when.tzinfo is None:
        when = when.replace(tzinfo=dt.UTC)
    return when.timestamp()


@click.command("from-tracks")
@click.argument("tracks")
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False), help="FILE.toml")
@click.option(
    "--tw-every-s",
    "tw_every_s",
    type=click.FloatRange(min=0.0, min_open=True),
    default=300.0,
    show_default=True,
    help="TW spacing along each flight, in its recorded time [s].",
)
@click.option(
    "--origin",
    "origin",
    help="LAT,LON [deg] of the scenario's ENU origin (default: the centre of the tracks' box).",
)
@click.option(
    "--types-from",
    "types_from",
    help='Column holding each flight\'s ICAO type code: params = "openap:<TYPE>".',
)
@click.option(
    "--start-utc",
    "start_utc",
    metavar="ISO8601",
    help="The recorded time that is t = 0 for every flight (no zone: UTC; default: the time "
    "with the most flights airborne over its first --tw-every-s).",
)
def from_tracks(
    tracks: str,
    out: str,
    tw_every_s: float,
    origin: str | None,
    types_from: str | None,
    start_utc: str | None,
) -> None:
    """Write a scenario of recorded ADS-B traffic (CSV or Parquet, traffic/OpenSky columns):
    TWs along each flight at its recorded positions and times, t = 0 one common recorded
    start; the flights that cannot be flown are reported one line each and left out
    (fleet/scenario/tracks.py)."""
    from fleet.scenario.track_files import read_tracks
    from fleet.scenario.tracks import (
        TracksError,
        TracksSpec,
        flight_count,
        scenario_from_tracks,
    )

    _writable(out, "--out")
    spec = TracksSpec(
        source=tracks,
        tw_every_s=tw_every_s,
        origin=_origin(origin),
        types_from=types_from,
        name=Path(out).stem,
        start_utc=_start_utc(start_utc),
        out=out,
    )
    try:
        table = read_tracks(tracks, types_from)
        with progress(flight_count(table), False, "planning flights", unit="flight") as bar:
            result = scenario_from_tracks(table, spec, progress=bar.update)
    except ScenarioError as exc:
        fail(str(exc))
    except TracksError as exc:
        for r in exc.rejected:
            click.echo(f"{tracks}: left out: {r}", err=True)
        fail(f"{tracks}: {exc}")
    for r in result.rejected:
        click.echo(f"{tracks}: left out: {r}", err=True)
    Path(out).write_text(result.text, encoding="utf-8")
    click.echo(
        f"wrote {out}: {len(result.written)} aircraft, {len(result.rejected)} flight(s) left out"
    )


@click.command("export-bluesky")
@click.argument("scenario")
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False), help="FILE.scn")
def export_bluesky(scenario: str, out: str) -> None:
    """Write the scenario's traffic as a BlueSky scenario: CRE, waypoints at the TWs with
    altitudes and speeds, an RTA at each (fleet/scenario/bluesky.py; docs/fleet.md lists
    what has no BlueSky equivalent)."""
    from fleet.scenario.bluesky import ExportError, to_bluesky

    _writable(out, "--out")
    try:
        sc = load_scenario(resolve_scenario_path(scenario))
        text = to_bluesky(sc)
    except ScenarioError as exc:
        fail(str(exc))
    except ExportError as exc:
        fail(f"{scenario}: {exc}")
    Path(out).write_text(text, encoding="utf-8")
    n = len(sc.aircraft)
    click.echo(f"wrote {out}: {n} aircraft, {sum(len(a.tws) for a in sc.aircraft)} TWs")


def register(group: click.Group) -> None:
    """Add the commands to the ``scenario`` group."""
    group.add_command(from_tracks)
    group.add_command(export_bluesky)


__all__ = ["export_bluesky", "from_tracks", "register"]
