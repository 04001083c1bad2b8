"""One or more agents in their own OS process, over Zenoh (`fleet run --mode processes`).

    python -m fleet.run.agent_process --scenario FILE --run-id RUN --aircraft ID [--aircraft ID2]
        --connect tcp/127.0.0.1:PORT [--router tcp/HOST:7447] [--seed S] [--wind-samples S]
        [--traffic-log N]

The MAVLink signing key comes in the environment (TWFLEET_SIGNING_KEY, 64 hex digits), never on
the command line. The process plans its aircraft, announces the plan, answers every state
with a command until the world ends the run (or its parent dies, or no state comes for
``--idle-s``), then publishes its AgentReport and exits 0.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

KEY_ENV = "TWFLEET_SIGNING_KEY"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fleet.run.agent_process")
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--run-id", required=True)
    ap.add_argument("--aircraft", action="append", required=True)
    ap.add_argument("--connect", action="append", default=[])
    ap.add_argument("--router")
    ap.add_argument("--seed", type=int)
    ap.add_argument("--wind-samples", type=int, default=4)
    ap.add_argument("--traffic-log", type=int, default=10)
    ap.add_argument("--idle-s", type=float, default=600.0)
    a = ap.parse_args(argv)
    from fleet.run.threads import single_blas_thread

    single_blas_thread()

    from comms.keys import mav_key
    from comms.mavlink.codec import FrameCache
    from comms.zenoh_bus import ZenohBus
    from fleet.run.agents import ensemble_of, make_agent
    from fleet.run.node import AgentNode
    from fleet.scenario import load_scenario
    from fleet.scenario.planning import plan_aircraft
    from fleet.world.wind.build import agent_forecast
    from logs.publisher import Publisher

    key_hex = os.environ.get(KEY_ENV, "")
    key = bytes.fromhex(key_hex) if key_hex else None
    sc = load_scenario(a.scenario)
    if a.seed is not None:
        sc = dataclasses.replace(sc, seed=a.seed)
    index = {ac.id: i for i, ac in enumerate(sc.aircraft)}
    unknown = [i for i in a.aircraft if i not in index]
    if unknown:
        print(f"error: {a.scenario}: no aircraft {', '.join(unknown)}", file=sys.stderr)
        return 2
    fc = agent_forecast(sc)
    forecast = fc.box_means if fc is not None else None
    o = sc.origin
    origin = (o.lat_deg, o.lon_deg, o.alt_m)
    bus = ZenohBus(connect=a.connect, router=a.router)
    tel = Publisher(bus, a.run_id, list(a.aircraft), origin, wind_samples=a.wind_samples)
    frames = FrameCache(key)  # each frame this process receives, decoded once
    nodes = []
    for aid in a.aircraft:
        ac = sc.aircraft[index[aid]]
        agent = make_agent(sc, ac, plan_aircraft(ac), forecast, ensemble_of(fc))
        nodes.append(
            AgentNode(
                agent,
                aircraft_id=aid,
                index=index[aid],
                bus=bus,
                run_id=a.run_id,
                origin=origin,
                model=ac.model,
                telemetry=tel,
                key=key,
                traffic_log=a.traffic_log,
                tw_sizes=[(tw.half_width_m, tw.half_height_m) for tw in ac.tws],
                frame_cache=frames,
            )
        )
    # announce once the world's subscription to the plans is known here (Zenoh's matching
    # status): an announcement made before would be lost, and the agent with it
    parent = os.getppid()
    if not bus.wait_subscribed(mav_key(a.run_id, a.aircraft[0], "plan"), a.idle_s):
        print(f"no world subscribed to the plans within {a.idle_s:g} s", file=sys.stderr)
        bus.close()
        return 3
    for nd in nodes:
        nd.announce()
    # until every node has its END, or the world is gone (the parent exited, or no step came
    # for idle_s): then there is no report to give
    last, done = time.monotonic(), [0] * len(nodes)
    for nd in nodes:
        while not nd.ended.wait(0.5):
            steps = [n.steps_done for n in nodes]
            if steps != done:
                done, last = steps, time.monotonic()
            if os.getppid() != parent or time.monotonic() - last > a.idle_s:
                break
        else:
            continue
        break
    else:
        for nd in nodes:
            nd.report()
        time.sleep(0.2)  # Zenoh has no flush: let the reports leave before the session closes
    for nd in nodes:
        nd.close()
    bus.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
