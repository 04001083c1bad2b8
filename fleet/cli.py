"""The ``fleet`` command line: a thin layer over library functions.

Exit status: 0 success, 1 runtime failure, 2 bad input (usage, or a scenario file that does not
validate; the error names the file, the key and the reason on one line).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import click

from fleet.scenario import Scenario, load_scenario, resolve_scenario_path
from fleet.terminal import bad_input, fail, progress


def _load(name: str) -> Scenario:
    return load_scenario(resolve_scenario_path(name))


def _floats(text: str, what: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise click.BadParameter(f"{what} must be comma-separated numbers, got {text!r}") from None
    if not vals:
        raise click.BadParameter(f"{what} is empty")
    return vals


def _warn_unflyable(source: str, aircraft_id: str, needed: str) -> None:
    """The stderr warning for a reference that needs a TAS outside the limits (fleet plan/run)."""
    click.echo(
        f"warning: {source}: aircraft {aircraft_id}: the reference cannot be flown in the "
        f"forecast wind ({needed}); expect Vmax/Vmin saturation and large errors there",
        err=True,
    )


def _out_dir(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    """An output directory option, created at parse time; one that cannot be is a usage error
    (exit 2) naming the option, not a traceback."""
    if value is None:
        return None
    try:
        Path(value).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise click.BadParameter(
            f"cannot create the directory {value!r}: {exc.strerror or exc}"
        ) from exc
    return value


def _out_file(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    """An output file's directory is created, as ``--out DIR`` is; one that cannot be is a usage
    error (exit 2) naming the option, not a traceback."""
    if value is None:
        return None
    parent = Path(value).parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        msg = f"cannot create the directory {str(parent)!r}: {exc.strerror}"
        raise click.BadParameter(msg) from exc
    return value


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="twfleet")
def main() -> None:
    """twfleet: multi-aircraft air-traffic simulation with Target Windows, stochastic MPC and
    a shared correlated wind field (Deori, 2015)."""


@main.command()
@click.argument("scenario")
@click.option(
    "--plot",
    "plot",
    type=click.Path(dir_okay=False),
    callback=_out_file,
    help="Write the slices to this PNG.",
)
@click.option(
    "--t-s", "t_s", default="0,600,1200", show_default=True, help="Times [s], comma-separated."
)
@click.option("--z-km", "z_km", default=6.0, show_default=True, type=float, help="Altitude [km].")
@click.option(
    "--json",
    "json_out",
    is_flag=False,
    flag_value="-",
    default=None,
    metavar="[OUT.json]",
    help="Print the statistics as JSON; with --probe, write the probes' winds to OUT.json.",
)
@click.option(
    "--probe",
    "probe_csv",
    type=click.Path(dir_okay=False),
    help="CSV of probes (lat_deg,lon_deg,alt_m,t_s): their forecast and truth wind (--json).",
)
@bad_input
def wind(
    scenario: str,
    plot: str | None,
    t_s: str,
    z_km: float,
    json_out: str | None,
    probe_csv: str | None,
) -> None:
    """Draw the forecast and stochastic wind at one altitude (thesis Fig. 2.1, 2.2) and print
    field statistics; or, with --probe, write the wind at the probes to --json OUT.json."""
    from fleet.world.wind.build import build_truth_wind
    from fleet.world.wind.slice import slice_statistics, wind_slice

    if probe_csv is not None:
        from fleet.cli_wind import write_probes

        if json_out in (None, "-"):
            raise click.BadParameter("--probe needs --json OUT.json", param_hint="--json")
        _out_file(click.get_current_context(), None, json_out)  # type: ignore[arg-type]
        n = write_probes(_load(scenario), probe_csv, json_out)
        click.echo(f"wrote {json_out} ({n} probes)", err=True)
        return

    times = sorted(_floats(t_s, "--t-s"))
    if any(t < 0 for t in times):
        raise click.BadParameter("times must be >= 0", param_hint="--t-s")
    if not 0.0 <= z_km <= 16.0:
        raise click.BadParameter(f"altitude {z_km} km outside [0, 16] km", param_hint="--z-km")
    sc = _load(scenario)
    t0 = time.perf_counter()
    truth = build_truth_wind(sc)
    build_s = time.perf_counter() - t0
    sl = wind_slice(truth, z_km * 1e3, times)
    stats = slice_statistics(sl)
    g = truth.grid
    header = {
        "scenario": sc.name,
        "seed": sc.seed,
        "preset": sc.wind.preset,
        "grid": {
            "nx": g.nx,
            "ny": g.ny,
            "nz": g.nz,
            "spacing_km": g.spacing_m / 1e3,
            "x_km": [g.x_m[0] / 1e3, g.x_m[-1] / 1e3],
            "y_km": [g.y_m[0] / 1e3, g.y_m[-1] / 1e3],
            "z_km": [g.z_m[0] / 1e3, g.z_m[-1] / 1e3],
        },
        "build_s": build_s,
        "z_km": z_km,
        "times": stats,
    }
    if json_out not in (None, "-"):  # --json OUT.json: the statistics there, the table here
        _out_file(click.get_current_context(), None, json_out)  # type: ignore[arg-type]
        Path(json_out).write_text(json.dumps(header, indent=2) + "\n")  # type: ignore[arg-type]
    if json_out == "-":
        click.echo(json.dumps(header, indent=2))
    else:
        gr = header["grid"]
        click.echo(
            f"{sc.name} (seed {sc.seed}, wind preset {sc.wind.preset!r}): grid {g.nx} x {g.ny} x "
            f"{g.nz} at {gr['spacing_km']:g} km, x {gr['x_km'][0]:.0f}..{gr['x_km'][1]:.0f} km, "
            f"y {gr['y_km'][0]:.0f}..{gr['y_km'][1]:.0f} km, levels {gr['z_km'][0]:.2f}.."
            f"{gr['z_km'][1]:.2f} km; built in {build_s:.2f} s"
        )
        click.echo(
            f"{'t [s]':>8} {'fc mean':>8} {'fc max':>8} {'fc |wz|':>8} {'st wx sd':>9} "
            f"{'st wy sd':>9} {'st wz sd':>9} {'k(z)':>6} {'kz(z)':>6}   (km/h, z = {z_km:g} km)"
        )
        for r in stats:
            click.echo(
                f"{r['t_s']:8.0f} {r['forecast_speed_mean_kmh']:8.1f}"
                f" {r['forecast_speed_max_kmh']:8.1f}"
                f" {r['forecast_wz_absmax_kmh']:8.2f} {r['stoch_wx_std_kmh']:9.2f}"
                f" {r['stoch_wy_std_kmh']:9.2f} {r['stoch_wz_std_kmh']:9.2f}"
                f" {r['expected_k_kmh']:6.2f} {r['expected_kz_kmh']:6.2f}"
            )
    if plot:
        from logs.wind_plot import plot_wind_slice

        out = plot_wind_slice(sl, plot, title=f"{sc.name}: truth wind (seed {sc.seed})")
        click.echo(f"wrote {out}", err=json_out == "-")


@main.command("plan")
@click.argument("scenario")
@click.option("--aircraft", "aircraft_id", help="Plan only this aircraft (default: all).")
@click.option(
    "--json", "json_out", type=click.Path(dir_okay=False), callback=_out_file, help="Plan JSON."
)
@click.option(
    "--plot", "plot", type=click.Path(dir_okay=False), callback=_out_file, help="Write a PNG here."
)
@bad_input
def plan_cmd(
    scenario: str, aircraft_id: str | None, json_out: str | None, plot: str | None
) -> None:
    """Plan the 4-D reference through each aircraft's Target Windows (thesis Chapter 4)."""
    from agents.trajectory import PlanError
    from agents.trajectory.export import trajectory_document
    from fleet.scenario.planning import plan_aircraft
    from fleet.world.airspeed import reference_airspeed
    from fleet.world.wind.build import agent_forecast

    sc = _load(scenario)
    forecast = agent_forecast(sc)
    chosen = [ac for ac in sc.aircraft if aircraft_id in (None, ac.id)]
    if not chosen:
        ids = ", ".join(ac.id for ac in sc.aircraft)
        raise click.BadParameter(
            f"no aircraft {aircraft_id!r} (have: {ids})", param_hint="--aircraft"
        )
    plans = []
    checks = []
    for ac in chosen:
        t0 = time.perf_counter()
        try:
            traj = plan_aircraft(ac)
        except PlanError as exc:
            fail(f"{sc.source}: aircraft {ac.id}: {exc}")
        dt = time.perf_counter() - t0
        plans.append((ac.id, traj))
        checks.append(reference_airspeed(traj, forecast, ac.params.v_min_ms, ac.params.v_max_ms))
        kinds = "".join("c" if leg.profile.kind == "constant" else "p" for leg in traj.legs)
        click.echo(
            f"{ac.id}: {len(traj.tws)} TWs, {len(traj.legs)} legs ({kinds}: c constant, p PWA), "
            f"path {traj.total_length / 1e3:.2f} km, {len(traj.primitives)} primitives, "
            f"planned in {dt:.3f} s; {checks[-1].describe()}"
        )
        if not checks[-1].ok:
            _warn_unflyable(sc.source, ac.id, checks[-1].describe())
    if json_out:
        doc = {"aircraft": [trajectory_document(i, t) for i, t in plans]}
        for entry, check in zip(doc["aircraft"], checks, strict=True):
            entry["forecast_tas_ms"] = check.as_dict()
        with open(json_out, "w", encoding="utf-8") as fh:
            json.dump(doc, fh)
        click.echo(f"wrote {json_out}")
    if plot:
        from logs.plan_plot import plot_plans

        click.echo(f"wrote {plot_plans(plans, plot)}")


def _print_table(doc: dict, wall_s: float) -> None:
    """summary.json as one row per aircraft."""
    acs = doc["aircraft"]
    steps = max(a["steps"] for a in acs)
    click.echo(
        f"{doc['scenario']} (seed {doc['seed']}): {len(acs)} aircraft, {steps} steps, "
        f"flown in {wall_s:.1f} s"
    )
    head = (
        f"{'aircraft':<10}{'steps':>6}{'median|xi|':>12}{'max|xi|':>10}{'bound viol':>12}"
        f"{'limit ratio':>13}{'solve ms':>10}{'fallbacks':>11}{'TWs':>5}{'worst dt':>10}"
    )
    click.echo(head)
    click.echo(f"{'':<10}{'':>6}{'m':>12}{'m':>10}{'% steps':>12}{'worst':>13}{'median':>10}")
    for a in acs:
        lim = max(a["limit_ratio_max"].values())
        tws = a["tw"]
        dt = max((abs(t["time_error_s"]) for t in tws), default=float("nan"))
        lost = "  (agent lost)" if a.get("agent_lost_at_s") is not None else ""
        click.echo(
            f"{a['id']:<10}{a['steps']:>6}{a['median_norm_xi_m']:>12.1f}"
            f"{a['max_norm_xi_m']:>10.1f}{100 * a['bound_violation_rate']:>12.1f}"
            f"{lim:>13.6f}{a['solve_ms']['median']:>10.2f}{a['fallbacks']:>11}{len(tws):>5}"
            f"{dt:>9.1f}s{lost}"
        )


def _print_summary(doc: dict, wall_s: float) -> None:
    if len(doc["aircraft"]) > 1:
        _print_table(doc, wall_s)
        return
    for a in doc["aircraft"]:
        click.echo(
            f"{doc['scenario']} (seed {doc['seed']}) {a['id']}: {a['steps']} steps"
            + f", flown in {wall_s:.1f} s"
        )
        sa = a["sum_abs_xi_m"]
        lim = max(a["limit_ratio_max"].values())
        held = "(every limit held)" if lim <= 1 + 1e-9 else "(a limit was exceeded)"
        rows = [
            ("median |xi|", f"{a['median_norm_xi_m']:.1f} m"),
            ("max |xi|", f"{a['max_norm_xi_m']:.1f} m"),
            ("sum |xi| (L, l, v)", f"{sa[0] / 1e3:.2f}, {sa[1] / 1e3:.2f}, {sa[2] / 1e3:.2f} km"),
            ("first-step bound violated", f"{100 * a['bound_violation_rate']:.1f} % of steps"),
            ("worst limit ratio", f"{lim:.9f} {held}"),
            ("scenarios N", str(a["n_scenarios"])),
            (
                "solve time",
                f"{a['solve_ms']['median']:.2f} ms median, {a['solve_ms']['p95']:.1f} p95",
            ),
            ("fallbacks", str(a["fallbacks"])),
        ]
        for name, value in rows:
            click.echo(f"  {name:<28} {value}")


@main.command("run")
@click.argument("scenario")
@click.option(
    "--out",
    "out",
    required=True,
    type=click.Path(file_okay=False),
    callback=_out_dir,
    help="Output dir.",
)
@click.option("--steps", type=click.IntRange(min=1), help="Control steps (default: duration/Ts).")
@click.option("--seed", type=click.IntRange(min=0), help="Override the scenario seed.")
@click.option("--run-id", "run_id", help="Run id in the bus keys (default: <scenario>-<seed>).")
@click.option(
    "--mode",
    type=click.Choice(["inprocess", "processes", "distributed"]),
    default="inprocess",
    show_default=True,
    help="inprocess: one process, the in-process bus; processes: each agent in its own OS "
    "process, over Zenoh; distributed: the world and the recorder only, the agents hosted by "
    "`fleet agent` on any machine that reaches --router.",
)
@click.option(
    "--wait-agents-s",
    type=click.FloatRange(min=0.0, min_open=True),
    default=60.0,
    show_default=True,
    help="distributed: how long the agent hosts have to claim every aircraft.",
)
@click.option(
    "--key-file",
    type=click.Path(dir_okay=False),
    help="The MAVLink signing key (64 hex digits or 32 bytes), shared with the agents; "
    "turns signing on.",
)
@click.option(
    "--timeout-s",
    type=click.FloatRange(min=0.0, min_open=True),
    default=10.0,
    show_default=True,
    help="processes: an agent silent this long at a step is lost (its aircraft flies u = 0).",
)
@click.option(
    "--startup-timeout-s",
    type=click.FloatRange(min=0.0, min_open=True),
    default=180.0,
    show_default=True,
    help="processes: the time every agent has to start and announce its plan.",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    help="inprocess: step the agents in N worker processes (default: the cores; one process "
    "below 4 aircraft per worker); results are bit-identical to --workers 1. Planning "
    "uses them too.",
)
@click.option(
    "--agents-per-process",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="processes: agents hosted by each agent process.",
)
@click.option(
    "--signing/--no-signing",
    default=None,
    help="MAVLink 2 signing with a fresh key per run (default: on with --mode processes).",
)
@click.option(
    "--router",
    help="processes, distributed: the Zenoh router (`fleet router`), e.g. tcp/10.0.0.5:7447.",
)
@click.option(
    "--zenoh-connect",
    "zenoh_connect",
    multiple=True,
    help="processes: also connect the world's session to this Zenoh endpoint (repeatable).",
)
@click.option(
    "--mavlink-udp",
    "mavlink_udp",
    help="Stream every aircraft's HEARTBEAT and ADSB_VEHICLE to HOST:PORT (a ground station).",
)
@click.option(
    "--wind-samples",
    type=click.IntRange(min=0),
    default=4,
    show_default=True,
    help="MPC wind scenarios recorded per aircraft and step.",
)
@click.option(
    "--traffic-log",
    type=click.IntRange(min=0),
    default=10,
    show_default=True,
    help="Nearest aircraft of each agent's traffic picture recorded per step.",
)
@click.option(
    "--chunk-s",
    type=click.FloatRange(min=0.0, min_open=True),
    default=5.0,
    show_default=True,
    help="Close an MCAP chunk at least every this many seconds of sim time.",
)
@click.option("--quiet", "-q", is_flag=True, help="No progress bar.")
@bad_input
def run_cmd(
    scenario: str,
    out: str,
    steps: int | None,
    seed: int | None,
    run_id: str | None,
    mode: str,
    timeout_s: float,
    startup_timeout_s: float,
    workers: int | None,
    wait_agents_s: float,
    key_file: str | None,
    agents_per_process: int,
    signing: bool | None,
    router: str | None,
    zenoh_connect: tuple[str, ...],
    mavlink_udp: str | None,
    wind_samples: int,
    traffic_log: int,
    chunk_s: float,
    quiet: bool,
) -> None:
    """Fly the scenario's aircraft under their scenario MPCs; record OUT/run.mcap and write
    OUT/summary.json."""
    from fleet.run.threads import single_blas_thread

    single_blas_thread()
    from agents.trajectory import PlanError
    from fleet.run.launch import OptionError, RunOptions, launch
    from fleet.run.session import RunError
    from fleet.world.airspeed import EVENT
    from fleet.world.plant import InitialStateError
    from logs.recording import RecordingError

    sc = _load(scenario)
    try:
        opts = RunOptions(
            mode=mode, steps=steps, seed=seed, run_id=run_id, signing=signing,
            timeout_s=timeout_s, startup_timeout_s=startup_timeout_s,
            agents_per_process=agents_per_process, router=router, zenoh_connect=zenoh_connect,
            mavlink_udp=mavlink_udp, wind_samples=wind_samples, traffic_log=traffic_log,
            chunk_s=chunk_s, workers=workers, key_file=Path(key_file) if key_file else None,
            wait_agents_s=wait_agents_s,
        )  # fmt: skip
    except OptionError as exc:
        raise click.BadParameter(str(exc), param_hint=exc.option) from None
    outdir = Path(out)

    def warn(t: float, aid: str, kind: str, reason: str) -> None:
        if kind == EVENT:  # at the start, before anything is flown
            _warn_unflyable(sc.source, aid, reason)

    total = steps if steps is not None else round(sc.duration_s / sc.aircraft[0].controller.ts_s)
    try:
        with progress(int(total), quiet, sc.name) as bar:
            outcome = launch(sc, outdir, opts, on_event=warn, progress=lambda k, n: bar.update(1))
    except OptionError as exc:
        raise click.BadParameter(str(exc), param_hint=exc.option) from None
    except (PlanError, RunError, InitialStateError) as exc:
        fail(f"{sc.source}: {exc}")
    except RecordingError as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(1)
    _print_summary(outcome.summary, outcome.wall_s)
    if outcome.lost:
        click.echo(f"agents lost: {', '.join(outcome.lost)} (their aircraft flew on with u = 0)")
    click.echo(
        f"wrote {outcome.summary_path} and {outcome.mcap_path} ({outcome.recorded} messages)"
    )


def _read_log(path: str, everything: bool = False):  # noqa: ANN202
    """The run log, or exit 2 with one line naming the file and the reason; a log cut short
    prints a warning naming how far its data reaches. Unless ``everything``, only the channels
    results need are read (logs.reader.RESULT_CHANNELS: not the Foxglove ones, the wind
    samples, the traffic pictures)."""
    import gc

    from logs.reader import RESULT_CHANNELS, LogError, read_run

    # a log command runs once and builds millions of objects without cycles (payloads, the
    # analysis' events): the cyclic collector would only traverse them over and over
    gc.disable()
    try:
        log = read_run(path, channels=None if everything else RESULT_CHANNELS)
    except LogError as exc:
        fail(f"{exc}")
    warning = log.contents.warning()
    if warning:
        click.echo(warning, err=True)
    return log


@main.command("router")
@click.option(
    "--listen",
    "listen",
    multiple=True,
    default=["tcp/0.0.0.0:7447"],
    show_default=True,
    help="Endpoint to listen on (repeatable).",
)
def router_cmd(listen: tuple[str, ...]) -> None:
    """Run Zenoh's router (zenoh's own router mode) for runs across machines, until
    interrupted (Ctrl-C, SIGTERM)."""
    import signal
    import threading

    from comms.zenoh_bus import open_router

    try:
        session = open_router(list(listen))
    except Exception as exc:  # zenoh.ZError: a bad endpoint, a port in use
        raise click.BadParameter(f"{', '.join(listen)}: {exc}", param_hint="--listen") from None
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    click.echo(f"router listening on {', '.join(listen)} (zid {session.zid()})", err=False)
    sys.stdout.flush()
    stop.wait()
    session.close()


@main.command("agent")
@click.argument("scenario")
@click.option("--router", required=True, help="The run's router, e.g. tcp/10.0.0.5:7447.")
@click.option("--run-id", "run_id", required=True, help="The run to join.")
@click.option("--aircraft", "aircraft", required=True, help="Aircraft to host: AC1,AC7,...")
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    help="Agent processes for these aircraft (default: the cores).",
)
@click.option(
    "--key-file",
    type=click.Path(dir_okay=False),
    help="The run's MAVLink signing key (the world's --key-file).",
)
@click.option(
    "--wait-s",
    type=click.FloatRange(min=0.0, min_open=True),
    default=60.0,
    show_default=True,
    help="How long to wait for the world to accept the claims.",
)
@bad_input
def agent_cmd(
    scenario: str,
    router: str,
    run_id: str,
    aircraft: str,
    workers: int | None,
    key_file: str | None,
    wait_s: float,
) -> None:
    """Host these aircraft's agents in a distributed run (`fleet run --mode distributed`)."""
    from fleet.run.threads import single_blas_thread

    single_blas_thread()
    from fleet.run.agent_host import AgentHost, AgentHostError
    from fleet.run.launch import OptionError, connect_router, read_key_file
    from fleet.run.workers import cores
    from logs.publisher import RUN_ID

    path = resolve_scenario_path(scenario)
    sc = load_scenario(path)
    if not RUN_ID.match(run_id):
        raise click.BadParameter(f"{run_id!r}: only letters, digits, '_', '.' and '-'",
                                 param_hint="--run-id")  # fmt: skip
    try:
        key = read_key_file(Path(key_file)) if key_file else None
        connect_router(router).close()  # reachable: say so now, not in the middle
    except OptionError as exc:
        raise click.BadParameter(str(exc), param_hint=exc.option) from None
    ids = [a.strip() for a in aircraft.split(",") if a.strip()]
    host = AgentHost(sc, path, router, run_id, ids, workers or cores(), key, wait_s)
    try:
        code = host.run()
    except AgentHostError as exc:
        fail(f"{exc}")
    sys.exit(code)


@main.command("summary")
@click.argument("mcap_file", type=click.Path(dir_okay=False))
def summary_cmd(mcap_file: str) -> None:
    """Print the run's summary.json, recomputed from its MCAP alone."""
    from fleet.analysis.summary import summary_from_log
    from logs.reader import LogError

    log = _read_log(mcap_file)
    try:
        doc = summary_from_log(log)
    except LogError as exc:
        fail(f"{exc}")
    click.echo(json.dumps(doc, indent=2))


@main.command("replay")
@click.argument("mcap_file", type=click.Path(dir_okay=False))
@click.option(
    "--rrd", "rrd", type=click.Path(dir_okay=False), callback=_out_file, help="Write an .rrd here."
)
@click.option("--spawn", is_flag=True, help="Spawn the native Rerun viewer and stream to it.")
@click.option(
    "--serve-web", "serve_web", is_flag=True, help="Serve a web viewer on 127.0.0.1 (Ctrl-C ends)."
)
@click.option("--web-port", type=click.IntRange(1, 65535), help="Port of the web viewer.")
@click.option(
    "--grpc-port",
    type=click.IntRange(1, 65535),
    default=9876,
    show_default=True,
    help="Port of the gRPC server the web viewer reads.",
)
def replay_cmd(
    mcap_file: str,
    rrd: str | None,
    spawn: bool,
    serve_web: bool,
    web_port: int | None,
    grpc_port: int,
) -> None:
    """Replay a run in Rerun, on the sim_time timeline (docs/telemetry.md lists the entities)."""
    from logs.replay import replay

    if not (rrd or spawn or serve_web):
        raise click.UsageError("choose at least one of --rrd, --spawn, --serve-web")
    log = _read_log(mcap_file)
    t0 = time.perf_counter()
    from fleet.analysis.analyze import log_separation

    sep = log_separation(log)  # the protected zones of the log's scenario
    url = replay(
        log,
        rrd=rrd,
        spawn=spawn,
        serve_web=serve_web,
        web_port=web_port,
        grpc_port=grpc_port,
        zone_m=(sep.h_m, sep.v_m),
    )
    n = sum(len(a.t) for a in log.aircraft.values())
    click.echo(
        f"{mcap_file}: {len(log.aircraft)} aircraft, {n} states replayed in "
        f"{time.perf_counter() - t0:.1f} s" + (f"; wrote {rrd}" if rrd else "")
    )
    if url:
        click.echo(f"serving {url} (web viewer on 127.0.0.1); Ctrl-C to stop")
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass


@main.command("plot")
@click.argument("mcap_file", type=click.Path(dir_okay=False))
@click.option(
    "--out", "out", required=True, type=click.Path(file_okay=False), callback=_out_dir,
    help="PNG dir.",
)  # fmt: skip
@click.option("--aircraft", "aircraft", multiple=True, help="Only these aircraft (repeatable).")
def plot_cmd(mcap_file: str, out: str, aircraft: tuple[str, ...]) -> None:
    """PNG figures of a run like the thesis' (trajectory, states, inputs, error, wind)."""
    from logs.run_plots import plot_run

    log = _read_log(mcap_file, everything=True)  # the wind samples too
    missing = [a for a in aircraft if a not in log.aircraft]
    if missing:
        raise click.BadParameter(
            f"no aircraft {', '.join(missing)} in the log (have: {', '.join(log.aircraft)})",
            param_hint="--aircraft",
        )
    paths = plot_run(log, out, list(aircraft) or None)
    click.echo(f"wrote {len(paths)} figures to {out}")


@main.command("analyze")
@click.argument("mcap_file", type=click.Path(dir_okay=False))
@click.option(
    "--json", "json_out", type=click.Path(dir_okay=False), callback=_out_file, help="JSON here."
)
@click.option(
    "--plot", "plot_dir", type=click.Path(file_okay=False), callback=_out_dir,
    help="PNGs into this dir.",
)  # fmt: skip
@click.option("--h-nm", type=float, help="Horizontal minimum [default: the scenario's, or 5].")
@click.option("--v-ft", type=float, help="Vertical minimum [default: the scenario's, or 1000].")
@click.option(
    "--lookahead-s", type=float, help="Conflict look-ahead [default: the scenario's, or 300]."
)
def analyze_cmd(
    mcap_file: str,
    json_out: str | None,
    plot_dir: str | None,
    h_nm: float | None,
    v_ft: float | None,
    lookahead_s: float | None,
) -> None:
    """Losses of separation, predicted conflicts (state- and intent-based), the minimum
    separation of each pair and TW compliance, from the MCAP alone. The minima and look-ahead
    not given are the [separation] of the scenario the log carries."""
    from fleet.analysis.analyze import analyze_log
    from logs.reader import LogError

    for name, val in (("--h-nm", h_nm), ("--v-ft", v_ft), ("--lookahead-s", lookahead_s)):
        if val is not None and not val > 0:
            raise click.BadParameter(f"must be > 0, got {val:g}", param_hint=name)
    log = _read_log(mcap_file)
    try:
        doc = analyze_log(log, h_nm, v_ft, lookahead_s)
    except LogError as exc:
        fail(f"{exc}")
    click.echo(
        f"{mcap_file}: {len(doc['aircraft'])} aircraft, t = {doc['time_s'][0]:g}-"
        f"{doc['time_s'][1]:g} s; minima {doc['h_nm']:g} NM / {doc['v_ft']:g} ft, "
        f"look-ahead {doc['lookahead_s']:g} s"
    )
    click.echo(f"losses of separation: {len(doc['los_events'])}")
    for e in doc["los_events"]:
        click.echo(
            f"  {e['pair'][0]:>8} {e['pair'][1]:<8} {e['start_s']:8.1f}-{e['end_s']:8.1f} s  "
            f"min {e['min_h_nm']:6.2f} NM {e['min_v_ft']:7.0f} ft at {e['t_min_s']:.1f} s"
        )
    for method, q in doc["alert_quality"].items():
        w = q["mean_warning_s"]
        click.echo(
            f"{method}-based alerts: {q['alerts']} ({q['true_alerts']} true, "
            f"{q['false_alerts']} false), missed {q['missed_alerts']}"
            + (f", mean warning {w:.0f} s" if w is not None else "")
        )
    click.echo("closest pairs:")
    for m in doc["min_separation"][:10]:
        click.echo(
            f"  {m['pair'][0]:>8} {m['pair'][1]:<8} {m['min_h_nm']:7.2f} NM "
            f"{m['min_v_ft']:7.0f} ft at {m['t_s']:.1f} s"
        )
    if json_out:
        with open(json_out, "w", encoding="utf-8") as fh:
            json.dump(doc, fh, indent=1)
        click.echo(f"wrote {json_out}")
    if plot_dir:
        from logs.separation_plots import plot_separation

        paths = plot_separation(log, doc, plot_dir)
        click.echo(f"wrote {', '.join(str(p) for p in paths)}")


@main.command("montecarlo")
@click.argument("scenario")
@click.option("-n", "n", type=click.IntRange(min=1), required=True, help="Runs.")
@click.option(
    "--jobs", type=click.IntRange(min=1), default=1, show_default=True, help="Worker processes."
)
@click.option(
    "--out",
    "out",
    type=click.Path(file_okay=False),
    callback=_out_dir,
    default="montecarlo",
    show_default=True,
    help="Output dir (a killed Monte Carlo resumes from it).",
)
@click.option("--seed", type=click.IntRange(min=0), help="Base seed (default: the scenario's).")
@click.option("--steps", type=click.IntRange(min=1), help="Control steps per run.")
@click.option("--keep-logs", is_flag=True, help="Keep every run's MCAP.")
@click.option(
    "--compare-no-wind",
    is_flag=True,
    help="Also fly every run with controllers that ignore the wind (Sim 3).",
)
@click.option("--epsilon-p", type=float, default=0.05, show_default=True, help="eps_p of (5.32).")
@click.option("--beta", type=float, default=1e-6, show_default=True, help="beta of (5.32).")
@click.option(
    "--scheduler",
    metavar="ADDRESS",
    help="Run the runs on this Dask scheduler (tcp://HOST:8786; the cluster extra).",
)
@click.option(
    "--scheduler-timeout",
    type=click.FloatRange(min=0, min_open=True),
    default=10.0,
    show_default=True,
    help="Seconds to reach the scheduler and find a worker.",
)
@click.option("--quiet", "-q", is_flag=True, help="No progress bar.")
@bad_input
def montecarlo_cmd(
    scenario: str,
    n: int,
    jobs: int,
    out: str,
    seed: int | None,
    steps: int | None,
    keep_logs: bool,
    compare_no_wind: bool,
    epsilon_p: float,
    beta: float,
    scheduler: str | None,
    scheduler_timeout: float,
    quiet: bool,
) -> None:
    """Validation (Sec. 5.5.4): N runs over independent wind realizations; hp of (5.32) and
    per-pair probabilities of LoS and conflict; DIR/montecarlo.json and the distributions."""
    from pathlib import Path

    from agents.trajectory import PlanError
    from fleet.analysis.montecarlo import ResumeError, run_montecarlo
    from fleet.run.cluster import SchedulerError
    from fleet.run.session import RunError
    from fleet.world.plant import InitialStateError
    from logs.montecarlo_plots import plot_distributions

    if not (0 < epsilon_p < 1 and 0 < beta < 1):
        raise click.BadParameter("--epsilon-p and --beta must lie in (0, 1)")
    if scheduler is not None and jobs > 1:
        raise click.UsageError(
            "--scheduler and --jobs > 1 are mutually exclusive (the cluster's workers run the runs)"
        )
    sc = _load(scenario)
    total = n * (2 if compare_no_wind else 1)
    t0 = time.perf_counter()
    try:
        with progress(total, quiet, f"{sc.name} Monte Carlo") as bar:
            doc = run_montecarlo(
                sc,
                n,
                Path(out),
                seed,
                steps,
                jobs,
                keep_logs,
                compare_no_wind,
                epsilon_p,
                beta,
                progress=bar.update,
                scheduler=scheduler,
                scheduler_timeout_s=scheduler_timeout,
            )
    except (PlanError, RunError, InitialStateError) as exc:
        fail(f"{sc.source}: {exc}")
    except SchedulerError as exc:
        fail(f"--scheduler {scheduler}: {exc}")
    except ResumeError as exc:
        fail(f"{exc}")
    plot_distributions(doc, out)
    click.echo(
        f"{sc.name}: {n} runs in {time.perf_counter() - t0:.1f} s; hp = {doc['hp_m']:.1f} m "
        f"(max over runs and steps of |xi|, (5.32))"
        + (
            f"; without the wind model hp = {doc['no_wind']['hp_m']:.1f} m"
            if "no_wind" in doc
            else ""
        )
    )
    if doc["guarantee"]:
        click.echo(
            f"guarantee: P(|xi| <= hp) >= {1 - epsilon_p:g} with confidence {1 - beta:g} "
            f"(Np = {doc['np_required']} runs needed, {n} flown)"
        )
    else:
        click.echo(
            f"the guarantee does NOT hold: {n} runs < Np = {doc['np_required']} needed for "
            f"eps_p = {epsilon_p:g}, beta = {beta:g}"
        )
    for p in sorted(doc["pairs"], key=lambda p: -p["p_los"])[:10]:
        if p["p_los"] > 0 or p["p_conflict"] > 0:
            click.echo(
                f"  {p['pair'][0]:>8} {p['pair'][1]:<8} P(LoS) {p['p_los']:.3f} "
                f"(upper {p['p_los_upper']:.3f}), P(conflict) {p['p_conflict']:.3f}"
            )
    click.echo(f"wrote {Path(out) / 'montecarlo.json'}")


@main.group()
def scenario() -> None:
    """Scenario files."""


@scenario.command("check")
@click.argument("files", nargs=-1, required=True)
@bad_input
def scenario_check(files: tuple[str, ...]) -> None:
    """Validate scenario files; the first error is printed on one line, exit status 2."""
    for f in files:
        sc = _load(f)
        click.echo(f"{f}: ok ({sc.name}, {len(sc.aircraft)} aircraft, {sc.duration_s:g} s)")


@scenario.command("new")
@click.option("--aircraft", "k", type=click.IntRange(min=1), required=True, help="Aircraft K.")
@click.option("--seed", type=click.IntRange(min=0), required=True, help="Seed of the draw.")
@click.option(
    "--out",
    "out",
    type=click.Path(dir_okay=False),
    required=True,
    callback=_out_file,
    help="FILE.toml",
)
@click.option(
    "--crossings",
    type=click.IntRange(min=0),
    help="Designed crossing points (pairs at the same point, altitude and time); default 1 "
    "with K >= 2.",
)
@click.option(
    "--merges",
    type=click.IntRange(min=0),
    help="Merging pairs (in trail after the merge point); default 1 when the crossings leave "
    "two aircraft for it.",
)
@click.option(
    "--box-km",
    type=float,
    default=300.0,
    show_default=True,
    help="Side of the square airspace box, centred on the origin [km].",
)
@click.option("--alt-km", default="6,10", show_default=True, help="Altitude band [km]: LOW,HIGH.")
@click.option(
    "--duration-s",
    type=float,
    default=900.0,
    show_default=True,
    help="Every aircraft's last TW time [s].",
)
@click.option(
    "--merge-gap-s",
    type=float,
    default=None,
    help="Time between the merging aircraft at the merge point [s]; default: that of 13 km in "
    "trail at the ground speed (60 s at 780 km/h; --types: the types' common speed).",
)
@click.option("--name", default="", help="Scenario name (default: traffic-K-seedS).")
@click.option("--types", default="", help="OpenAP types to mix: A320,B738,A333 (AC n the n-th).")
def scenario_new(
    k: int,
    seed: int,
    out: str,
    crossings: int | None,
    merges: int | None,
    box_km: float,
    alt_km: str,
    duration_s: float,
    merge_gap_s: float | None,
    name: str,
    types: str,
) -> None:
    """Write a traffic scenario: crossing and merging flows in an airspace box, 4-8 feasible
    TWs per aircraft, separated but for the designed crossings (fleet/scenario/traffic.py)."""
    from fleet.scenario.traffic import GeneratorError, TrafficSpec, generate

    if crossings is None:
        crossings = 1 if k >= 2 else 0
    if merges is None:
        merges = 1 if k >= 2 * crossings + 2 else 0
    lo_hi = _floats(alt_km, "--alt-km")
    if len(lo_hi) != 2:
        raise click.BadParameter(f"expected LOW,HIGH, got {alt_km!r}", param_hint="--alt-km")
    spec = TrafficSpec(
        aircraft=k,
        seed=seed,
        box_km=box_km,
        alt_km=(lo_hi[0], lo_hi[1]),
        crossings=crossings,
        merges=merges,
        duration_s=duration_s,
        merge_gap_s=merge_gap_s,
        name=name,
        types=tuple(t.strip() for t in types.split(",")) if types.strip() else (),
    )
    try:
        with progress(k, False, f"drawing {k} aircraft", unit="aircraft") as bar:
            text = generate(spec, progress=bar.update)
    except GeneratorError as exc:
        fail(f"{exc}")
    with open(out, "w", encoding="utf-8") as fh:
        fh.write(text)
    click.echo(
        f"wrote {out}: {k} aircraft, {crossings} crossing(s), {merges} merge(s), {duration_s:g} s"
    )


@scenario.command("list")
def scenario_list() -> None:
    """List the shipped scenarios."""
    from fleet.scenario import shipped_scenarios

    for name in shipped_scenarios():
        click.echo(name)


from fleet.cli_aircraft import aircraft as _aircraft  # noqa: E402

main.add_command(_aircraft)

from fleet.cli_tracks import register as _register_tracks  # noqa: E402

_register_tracks(scenario)  # from-tracks, export-bluesky

if __name__ == "__main__":  # pragma: no cover
    main()
