"""The in-process host: every aircraft's Agent in this process, each behind its AgentNode on
the recording's bus (an InProcessBus calls them synchronously inside ``publish``), the world
in lockstep with them."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from comms.mavlink.codec import FrameCache, MavDecoder
from fleet.run.agents import ensemble_of, make_agent
from fleet.run.lockstep import LockstepWorld, StepTraffic, WorldRecord
from fleet.run.node import AgentNode, delivery
from fleet.run.prepare import PreparedRun, Progress
from logs.recording import Recording


@dataclass
class InProcessHost:
    """``key`` signs every MAVLink frame; ``bridge`` receives every aircraft's HEARTBEAT and
    ADSB_VEHICLE each step; ``traffic_log`` nearest aircraft of each traffic picture are
    recorded."""

    key: bytes | None = None
    bridge: Callable[[bytes], None] | None = None
    traffic_log: int = 10
    # each agent parses its own state payload from the bus, as an agent process does, instead
    # of the step's traffic decoded once for all (the same run; a test that edits payloads on
    # the bus needs them there)
    payloads: bool = False

    def fly(
        self, prep: PreparedRun, recording: Recording, progress: Progress | None = None
    ) -> WorldRecord:
        sc, bus, pub = prep.scenario, recording.bus, recording.publisher
        fc = prep.wind.forecast
        forecast = fc.box_means if fc is not None else None
        # every ADSB_VEHICLE and intent frame decoded once, not once per agent (the world's
        # decoder takes the intents from the commands into it)
        frames = FrameCache(self.key)
        nodes = [
            AgentNode(
                make_agent(sc, ac, plan, forecast, ensemble_of(fc)),
                aircraft_id=ac.id,
                index=i,
                bus=bus,
                run_id=recording.run_id,
                origin=prep.origin,
                model=ac.model,
                telemetry=pub,
                key=self.key,
                traffic_log=self.traffic_log,
                tw_sizes=[(tw.half_width_m, tw.half_height_m) for tw in ac.tws],
                frame_cache=frames,
            )
            for i, (ac, plan) in enumerate(zip(sc.aircraft, prep.plans, strict=True))
        ]

        # each step's traffic handed over whole: every aircraft's frames decoded once for
        # all the agents (not each agent's payload parsed)
        def failed(exc: Exception) -> None:  # counted as the bus counts a callback's error
            bus.errors = getattr(bus, "errors", 0) + 1
            bus.last_error = exc

        deliver = None
        if not self.payloads:
            handover = delivery(nodes, MavDecoder(self.key, frames), prep.origin, failed)

            def deliver(step: StepTraffic) -> None:  # only the aircraft someone has in range
                handover(step.part(step.agents))

        lw = LockstepWorld(
            sc, prep.world, prep.plans, bus, run_id=recording.run_id, telemetry=pub,
            key=self.key, timeout_s=0.0, bridge=self.bridge, frame_cache=frames,
            deliver=deliver,
        )  # fmt: skip
        try:
            for nd in nodes:
                nd.announce()
            lw.wait_ready(0.0)
            wr = lw.run(prep.steps, prep.t0, prep.ts, progress)
            lw.stop_agents()
            for nd in nodes:
                nd.report()
            lw.report()
        finally:
            lw.close()
            for nd in nodes:
                nd.close()
        return wr


__all__ = ["InProcessHost"]
