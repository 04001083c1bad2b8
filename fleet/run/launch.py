"""``fleet run`` as a library call: the run's options, the bus, the MAVLink UDP bridge and the
host they name, built, flown into OUT (fleet.run.session.run_to_directory) and closed.

    outcome = launch(scenario, Path("out"), RunOptions(mode="processes"))
"""

from __future__ import annotations

import dataclasses
import secrets
from collections.abc import Callable
from dataclasses import KW_ONLY, dataclass
from pathlib import Path
from typing import Literal

from comms.bus import Bus
from fleet.run.prepare import Host, Progress
from fleet.run.session import RunOutcome, default_run_id, run_to_directory
from fleet.run.workers import cores, worker_count
from fleet.scenario import Scenario
from logs.publisher import RUN_ID

Mode = Literal["inprocess", "processes", "distributed"]
MODES = ("inprocess", "processes", "distributed")


class OptionError(ValueError):
    """A run option that cannot be used (``option`` names it, as the CLI spells it)."""

    def __init__(self, option: str, reason: str) -> None:
        super().__init__(reason)
        self.option = option


@dataclass(frozen=True)
class RunOptions:
    """The options of a run (``fleet run``'s flags, same names and defaults)."""

    mode: Mode = "inprocess"
    steps: int | None = None
    seed: int | None = None
    run_id: str | None = None  # default <scenario>-<seed>
    _: KW_ONLY
    signing: bool | None = None  # sign every MAVLink frame; default: on in processes mode
    timeout_s: float = 10.0
    startup_timeout_s: float = 120.0
    agents_per_process: int = 1
    router: str | None = None  # tcp/HOST:PORT of a zenohd router
    zenoh_connect: tuple[str, ...] = ()
    mavlink_udp: str | None = None  # HOST:PORT
    wind_samples: int = 4
    traffic_log: int = 10
    chunk_s: float = 5.0
    workers: int | None = None  # agent worker processes (in-process mode); default: the cores
    key_file: Path | None = None  # the MAVLink signing key (64 hex digits or 32 bytes)
    wait_agents_s: float = 60.0  # distributed: how long the agent hosts have to claim

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise OptionError("--mode", f"{self.mode!r}: one of {', '.join(MODES)}")
        if self.workers is not None and self.workers < 1:
            raise OptionError("--workers", f"must be >= 1, got {self.workers}")
        if self.mode == "distributed":
            if not self.router:
                raise OptionError("--router", "a distributed run needs the router: tcp/HOST:PORT")
            if not self.run_id:
                raise OptionError(
                    "--run-id", "a distributed run needs an explicit run id (the agents use it)"
                )
            if self.signed and self.key_file is None:
                raise OptionError(
                    "--key-file",
                    "a distributed run signs MAVLink with a key its agents share: give the key "
                    "file (or --no-signing)",
                )

    @property
    def worker_processes(self) -> int:
        return self.workers if self.workers is not None else cores()

    @property
    def signed(self) -> bool:
        if self.signing is not None:
            return self.signing
        return self.mode != "inprocess" or self.key_file is not None


def run_id_for(scenario: Scenario, options: RunOptions) -> str:
    """The run id: given, or <scenario>-<seed>; OptionError unless it can name bus keys."""
    rid = options.run_id or default_run_id(scenario.name, scenario.seed)
    if not RUN_ID.match(rid):
        raise OptionError("--run-id", f"{rid!r}: only letters, digits, '_', '.' and '-'")
    return rid


def connect_router(router: str, option: str = "--router") -> Bus:
    """A ZenohBus, client of ``router``; OptionError naming the option when it is unreachable."""
    from comms.zenoh_bus import ZenohBus

    try:
        return ZenohBus(router=router)
    except Exception as exc:  # zenoh.ZError: no connection, a bad endpoint
        raise OptionError(option, f"{router}: cannot connect: {exc}") from None


def read_key_file(path: Path, option: str = "--key-file") -> bytes:
    """A MAVLink signing key from a file: 64 hex digits (whitespace ignored) or 32 raw bytes;
    OptionError naming the option and the file otherwise."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise OptionError(option, f"{path}: cannot read: {exc.strerror or exc}") from None
    text = raw.decode("ascii", errors="replace").strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    if len(raw) == 32:
        return raw
    raise OptionError(option, f"{path}: a key is 64 hex digits or 32 bytes, got {len(raw)} bytes")


def _bridge(options: RunOptions) -> Callable[[bytes], None] | None:
    from comms.udp_bridge import UdpBridge, parse_hostport

    if not options.mavlink_udp:
        return None
    try:
        return UdpBridge(*parse_hostport(options.mavlink_udp))
    except (ValueError, OSError) as exc:
        raise OptionError("--mavlink-udp", str(exc)) from None


def _host(
    options: RunOptions, out: Path, key: bytes | None, bridge: object, aircraft: int
) -> tuple[Host, Bus | None]:
    if options.mode == "inprocess":
        n = worker_count(options.worker_processes, aircraft)
        if n > 1:
            from fleet.run.workers import WorkersHost

            host = WorkersHost(
                n, key=key, bridge=bridge, traffic_log=options.traffic_log,
                timeout_s=max(options.timeout_s, 60.0),
            )  # fmt: skip
            return host, None
        from fleet.run.inprocess import InProcessHost

        return InProcessHost(key=key, bridge=bridge, traffic_log=options.traffic_log), None
    from comms.zenoh_bus import ZenohBus, free_tcp_port
    from fleet.run.processes import ProcessesHost

    router = options.router
    if options.mode == "distributed":
        from fleet.run.distributed import DistributedHost

        bus = connect_router(router)
        host = DistributedHost(
            bus, wait_agents_s=options.wait_agents_s, key=key, timeout_s=options.timeout_s,
            startup_timeout_s=options.startup_timeout_s, bridge=bridge,
            wind_samples=options.wind_samples, traffic_log=options.traffic_log,
        )  # fmt: skip
        return host, bus
    bus = ZenohBus(
        listen=[] if router else [f"tcp/127.0.0.1:{free_tcp_port()}"],
        connect=list(options.zenoh_connect),
        router=router,
    )
    host = ProcessesHost(
        out / "agents", key=key, timeout_s=options.timeout_s,
        startup_timeout_s=options.startup_timeout_s,
        agents_per_process=options.agents_per_process, router=router, bridge=bridge,
        traffic_log=options.traffic_log,
    )  # fmt: skip
    return host, bus


def launch(
    scenario: Scenario,
    out: Path,
    options: RunOptions,
    *,
    on_event: Callable[[float, str, str, str], None] | None = None,
    progress: Progress | None = None,
) -> RunOutcome:
    """Fly ``scenario`` as ``options`` say into OUT (run.mcap, summary.json; agent logs under
    OUT/agents in processes mode). OptionError names a bad option."""
    if options.seed is not None:
        scenario = dataclasses.replace(scenario, seed=int(options.seed))
    rid = run_id_for(scenario, options)
    if options.key_file is not None:
        key = read_key_file(options.key_file) if options.signed else None
    else:
        key = secrets.token_bytes(32) if options.signed else None
    bridge = _bridge(options)
    bus = None
    try:
        host, bus = _host(options, out, key, bridge, len(scenario.aircraft))
        workers = getattr(host, "workers", 1)
        return run_to_directory(
            scenario, out, host, bus=bus, steps=options.steps, run_id=rid,
            metadata={
                "mode": options.mode, "signing": "on" if key else "off", "workers": str(workers),
            },
            wind_samples=options.wind_samples, chunk_s=options.chunk_s, on_event=on_event,
            progress=progress, plan_workers=options.worker_processes,
        )  # fmt: skip
    finally:
        if bus is not None:
            bus.close()
        if bridge is not None:
            bridge.close()  # type: ignore[attr-defined]


__all__ = [
    "MODES",
    "Mode",
    "OptionError",
    "RunOptions",
    "launch",
    "connect_router",
    "read_key_file",
    "run_id_for",
]
