"""Intents on the bus: TWFLEET_INTENT + TWFLEET_INTENT_PATH round trips, each agent's picture
of the intents of the aircraft in ADS-B range, forged intents dropped and counted, and the
processes mode forwarding the same intents as the in-process one."""

from __future__ import annotations

import dataclasses
import math
import tempfile
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from agents.agent import Agent
from agents.avoidance import expected_paths
from agents.traffic import Intent, NextTW, horizon_bounds, next_tw
from agents.units import M_PER_NM
from comms.bus import InProcessBus
from comms.mavlink.codec import (
    INTENT_CHUNK,
    IntentError,
    MavDecoder,
    MavEncoder,
    assemble_intent,
    icao_address,
    split_frames,
    system_ids,
)
from comms.mavlink.dialect import mavlink as M
from fleet.run import node as agent_node
from fleet.run.node import judge_intent
from fleet.run.session import recording_for, run
from tests.conftest import line_scenario

KEY = bytes(range(32))
F32_RTOL = 2.0**-24  # a double rounded to the nearest float32


def _intent(m: int, two_norm: bool, seed: int = 0, tw: NextTW | None = None) -> Intent:
    rng = np.random.default_rng(seed)
    h = rng.uniform(0, 900, (m, 1)) if two_norm else rng.uniform(0, 300, (m, 3))
    h[m // 2] = np.nan  # a step the MPC gave no bound for
    b, two = horizon_bounds(h, m)
    assert two is two_norm
    return Intent(
        icao=icao_address("AC7"),
        step=41,
        t_s=82.0,
        ts_s=2.0,
        positions=rng.normal(0, 1e5, (m, 3)) + [0, 0, 6e3],
        bounds=b,
        two_norm=two,
        next_tw=tw,
    )


# ---------------------------------------------------------------------------------------------
# the messages


@pytest.mark.parametrize("m", [20, 7, 33, 1, 6])
@pytest.mark.parametrize("two_norm", [False, True])
@pytest.mark.parametrize("key", [None, KEY])
def test_an_intent_round_trips_through_its_frames(m: int, two_norm: bool, key: bytes | None):
    tw = NextTW(3, 300.0, 1.5e5 + 1 / 3, -2e4, 6000.25)
    it = _intent(m, two_norm, tw=tw if m != 6 else None)
    frames = split_frames(MavEncoder(*system_ids(6), key, link_id=1).intent(it))
    assert frames is not None and len(frames) == 1 + math.ceil(m / INTENT_CHUNK)
    assert all(f[1] <= 255 for f in frames)  # MAVLink 2 payload length
    msgs = MavDecoder(key).decode(b"".join(frames))
    assert [x.get_msgId() for x in msgs] == [M.MAVLINK_MSG_ID_TWFLEET_INTENT] + [
        M.MAVLINK_MSG_ID_TWFLEET_INTENT_PATH
    ] * (len(frames) - 1)
    got = assemble_intent(msgs[0], msgs[:0:-1], Intent)  # the path in any order
    assert (got.icao, got.step, got.t_s, got.ts_s, got.two_norm) == (
        it.icao, it.step, it.t_s, it.ts_s, two_norm,
    )  # fmt: skip
    assert got.next_tw == it.next_tw  # doubles: exact
    assert np.array_equal(got.positions, it.positions)  # doubles: exact
    np.testing.assert_allclose(got.bounds, it.bounds, rtol=F32_RTOL, atol=1e-9)
    assert np.array_equal(got.bounds, it.bounds.astype(np.float32), equal_nan=True)
    assert np.array_equal(np.isnan(got.bounds), np.isnan(it.bounds))
    if two_norm:
        assert np.array_equal(got.bounds[:, 0], got.bounds[:, 2], equal_nan=True)
    h = msgs[0]
    b1 = [h.bound1_along, h.bound1_lateral, h.bound1_vertical]
    assert np.array_equal(b1, got.first_bound, equal_nan=True)
    assert got.horizon == m and np.array_equal(got.times, 82.0 + 2.0 * np.arange(1, m + 1))
    assert got == assemble_intent(msgs[0], msgs[1:], Intent)
    assert not got.positions.flags.writeable and not got.bounds.flags.writeable


def test_an_intent_carries_its_resolutions() -> None:
    """TWFLEET_RESOLUTION: one per conflict the sender resolves, after the path messages;
    times as doubles (exact), normals as floats; the header counts them."""
    res = ((icao_address("AC2"), 60.0, 61.5, 400.25, 0.6, -0.8, 0.0, 1234.5 + 1 / 3, -12.25),
           (icao_address("AC9"), 70.0, 80.0, 90.0, 0.0, 0.0, -1.0, 8000.0, 0.1))  # fmt: skip
    it = dataclasses.replace(_intent(20, False), resolutions=res)
    msgs = MavDecoder().decode(MavEncoder(*system_ids(6)).intent(it))
    assert msgs[0].resolutions == 2
    assert [x.get_msgId() for x in msgs[-2:]] == [M.MAVLINK_MSG_ID_TWFLEET_RESOLUTION] * 2
    got = assemble_intent(msgs[0], msgs[:0:-1], Intent)
    f32 = [tuple(np.float32(v).item() if i in (4, 5, 6, 8) else v for i, v in enumerate(r))
           for r in res]  # fmt: skip
    # bounds as floats (the round-trip test above); resolutions sorted by intruder, in any order
    assert got == dataclasses.replace(it, bounds=got.bounds, resolutions=f32)
    assert got.resolving(icao_address("AC9")).nz == -1.0
    assert got.resolving(icao_address("AC2"))[:4] == res[0][:4]
    assert got.resolving(icao_address("AC3")) is None
    np.testing.assert_allclose(got.resolving(icao_address("AC2"))[4:], res[0][4:], rtol=F32_RTOL)
    assert got.resolving(icao_address("AC2")).offset == 1234.5 + 1 / 3  # a double: exact

    # the header's count, foreign, repeated, non-unit, empty-window, self-aimed or doubled
    # ones make no intent
    def frames(r: tuple) -> list:
        return MavDecoder().decode(
            MavEncoder(*system_ids(6)).intent(dataclasses.replace(it, resolutions=r))
        )

    other = MavDecoder().decode(
        MavEncoder(*system_ids(6)).intent(dataclasses.replace(it, step=42, resolutions=res))
    )
    head, body = msgs[0], msgs[1:]
    cases = [(head, body[:-1]), (head, [*body, body[-1]]), (head, [*body[:-1], other[-1]])]
    a2 = icao_address("AC2")
    for r in [((a2, 1.0, 2.0, 3.0, 0.6, 0.6, 0.0),), ((a2, 1.0, 5.0, 3.0, 1.0, 0.0, 0.0),),
              ((it.icao, 1.0, 2.0, 3.0, 1.0, 0.0, 0.0),), (res[0], res[0]),
              ((a2, 1.0, 2.0, 3.0, 1.0, 0.0, 0.0, float("nan"), 0.0),)]:  # fmt: skip
        f = frames(r)
        cases.append((f[0], f[1:]))
    for h, paths in cases:
        with pytest.raises(IntentError):
            assemble_intent(h, paths, Intent)


def test_horizon_bounds_and_the_next_tw() -> None:
    h2 = np.array([[4.0], [np.nan], [-1e-12]])
    b, two = horizon_bounds(h2, 3)
    assert two and np.array_equal(b, [[2.0] * 3, [np.nan] * 3, [0.0] * 3], equal_nan=True)
    h3 = np.arange(6.0).reshape(2, 3)
    b, two = horizon_bounds(h3, 2)
    assert not two and np.array_equal(b, h3) and b is not h3
    assert np.isnan(horizon_bounds(np.zeros((0, 3)), 4)[0]).all()

    @dataclasses.dataclass
    class TW:
        position: np.ndarray
        t_s: float

    tws = [TW(np.array([0.0, 0, 6e3]), 0.0), TW(np.array([1e4, 2e4, 7e3]), 60.0)]
    assert next_tw(tws, 0.0) == NextTW(2, 60.0, 1e4, 2e4, 7e3)
    assert next_tw(tws, 59.9) == NextTW(2, 60.0, 1e4, 2e4, 7e3)
    assert next_tw(tws, 60.0) is None
    assert next_tw(tws, -1.0).index == 1


def test_a_part_missing_repeated_or_foreign_makes_no_intent() -> None:
    it = _intent(20, False)
    enc = MavEncoder(*system_ids(6))
    head, *path = MavDecoder().decode(enc.intent(it))
    other = MavDecoder().decode(enc.intent(dataclasses.replace(it, step=42)))
    for paths in (path[:-1], path[1:], [*path, path[2]], [*path[:2], other[3], *path[3:]]):
        with pytest.raises(IntentError):
            assemble_intent(head, paths, Intent)
    with pytest.raises(IntentError, match="first-step bounds"):
        bad = MavDecoder().decode(enc.intent(dataclasses.replace(it, bounds=it.bounds + 1)))
        assemble_intent(head, bad[1:], Intent)
    # judged as a receiver does: the source its ADSB_VEHICLE came from vouches for it
    src = system_ids(6)
    assert judge_intent([head, *path], src) == (0, 0, assemble_intent(head, path, Intent))
    assert judge_intent([head, *path], None)[1:] == (5, None)  # not in the payload's traffic
    spoof = MavDecoder().decode(MavEncoder(200, 1).intent(it))
    wrong, bad_n, got = judge_intent([head, *path, *spoof], src)
    assert (wrong, bad_n) == (5, 0) and got is not None  # the forgery alone is dropped
    assert judge_intent([head, *path[:-1]], src)[1:] == (4, None)
    assert judge_intent([head, *path, head], src)[1:] == (6, None)


def test_encoders_synced_to_the_wall_clock_start_streams_a_receiver_takes() -> None:
    """A receiver refuses a new stream more than a minute behind the newest timestamp it has
    seen (pymavlink's rule): an agent's encoder made two minutes before the others (it planned
    first) is refused until synced to the wall clock, as every encoder is each step."""
    two_min = 2 * 60 * 100_000  # signing timestamps count 10 us
    it = _intent(7, False)
    dec = MavDecoder(KEY)
    fresh = MavEncoder(*system_ids(1), KEY, link_id=1)
    assert len(dec.decode(fresh.intent(it))) == 3
    early = MavEncoder(*system_ids(0), KEY, link_id=1)
    early.mav.signing.timestamp -= two_min
    assert dec.decode(early.intent(it)) == [] and dec.counts.dropped["bad_signature"] == 3
    synced = MavEncoder(*system_ids(2), KEY, link_id=1)
    synced.mav.signing.timestamp -= two_min
    synced.sync()
    assert len(dec.decode(synced.intent(it))) == 3
    t = fresh.mav.signing.timestamp
    fresh.sync(0)  # never back
    assert fresh.mav.signing.timestamp == t
    plain = MavEncoder(*system_ids(3))
    plain.sync()  # unsigned: nothing to move
    assert plain.mav.signing.timestamp == 0


# ---------------------------------------------------------------------------------------------
# the flow: three aircraft on a line, C out of A's range

R_KM = 150 * M_PER_NM / 1e3
# B 1 km inside A's 150 NM range, C 1 km outside it (2 km from B); B flies a 2-norm program
# and another horizon
LINE_AC = {
    "A": (-140.0, 20, "componentwise"),
    "B": (-140.0 + R_KM - 1.0, 13, "two-norm"),
    "C": (-140.0 + R_KM + 1.0, 20, "componentwise"),
}
NEIGHBOURS = {"A": {"B"}, "B": {"A", "C"}, "C": {"B"}}


def _line():  # noqa: ANN202
    return line_scenario(LINE_AC)


class Spy:
    """Every AgentStep each agent made, and after every state each node took in: its intents
    and its decoder's counts."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.steps: dict[str, dict[int, object]] = defaultdict(dict)
        self.pictures: dict[str, list[tuple[int, dict, dict]]] = defaultdict(list)
        self.plans: dict[str, list] = {}
        spy = self
        real_step, real_state = Agent.step, agent_node.AgentNode._on_state
        real_take = agent_node.AgentNode.take_step
        real_control = agent_node.AgentNode.control

        def control(node, k, t, state, ahead=None):  # noqa: ANN001, ANN202
            spy.plans[node.id] = node.agent.plan.tws
            node.agent._spy = (node.id, k)
            return real_control(node, k, t, state, ahead)

        def step(agent, t, state, traffic=None, ahead=None):  # noqa: ANN001, ANN202
            st = real_step(agent, t, state, traffic, ahead)
            aid, k = agent._spy
            spy.steps[aid][k] = st
            return st

        def took(real):  # noqa: ANN001, ANN202
            # a step comes as a payload (_on_state) or as a host's decoded table (take_step,
            # which falls back to _on_state for rows it cannot share): recorded once
            def took_in(node, *a, **kw):  # noqa: ANN001, ANN002, ANN003, ANN202
                if getattr(node, "_spy_in", False):
                    return real(node, *a, **kw)
                before = node.steps_done
                node._spy_in = True
                try:
                    out = real(node, *a, **kw)
                finally:
                    node._spy_in = False
                spy.pictures[node.id].append(
                    (before, dict(node.intents), dict(node.dec.counts.as_dict()))
                )
                return out

            return took_in

        monkeypatch.setattr(agent_node.AgentNode, "control", control)
        monkeypatch.setattr(agent_node.AgentNode, "_on_state", took(real_state))
        monkeypatch.setattr(agent_node.AgentNode, "take_step", took(real_take))
        monkeypatch.setattr(Agent, "step", step)


def _check_intent(got: Intent, sent: object, k: int, tws: list) -> None:
    """``got``: the intent of step k as a receiver holds it; ``sent``: the sender's AgentStep."""
    assert got.step == k and got.t_s == 2.0 * k and got.ts_s == 2.0
    assert np.array_equal(got.positions, sent.predicted)
    h = sent.mpc.h
    assert got.two_norm is (h.shape[1] == 1)
    # the bounds: the spread of the sender's scenario positions about its predicted ones
    np.testing.assert_allclose(got.bounds, sent.spread, rtol=F32_RTOL, atol=1e-9)
    # |W_j - mean W| <= max W - min W <= 2 max_j |e + W_j| = 2 h: within twice the bound
    assert np.all(got.bounds[:, 0] <= 2 * (np.sqrt(h[:, 0]) if got.two_norm else h[:, 0]) + 1e-6)
    tw = tws[1]  # TW 2 is the next one until its time
    assert got.next_tw == NextTW(2, tw.t_s, *tw.position.tolist())


def test_each_agent_holds_the_intents_of_the_aircraft_in_range(monkeypatch, tmp_path: Path):
    sc = _line()
    spy = Spy(monkeypatch)
    steps = 4
    with recording_for(sc, "line", path=tmp_path / "line.mcap") as rec:
        recs = run(sc, steps=steps, recording=rec, key=KEY)
    icao = {a: icao_address(a) for a in LINE_AC}
    name = {v: a for a, v in icao.items()}
    for a in LINE_AC:
        pics = spy.pictures[a]
        assert [k for k, _, _ in pics] == [*range(steps), steps]  # steps 0..K-1, then END
        assert pics[0][1] == {} and pics[-1][1] == {}  # none before step 1, none at the end
        for k, intents, counts in pics[1:-1]:
            assert {name[i] for i in intents} == NEIGHBOURS[a], (a, k)
            for i, got in intents.items():
                _check_intent(got, spy.steps[name[i]][k - 1], k - 1, spy.plans[name[i]])
            assert counts["bad_intent"] == counts["wrong_source"] == 0
            assert counts["bad_signature"] == 0
    for k in range(1, steps):  # one decoding per process: its receivers share the Intent
        b_in_a = spy.pictures["A"][k][1][icao["B"]]
        assert b_in_a is spy.pictures["C"][k][1][icao["B"]]
    from logs.reader import read_run

    log = read_run(tmp_path / "line.mcap")  # a live run keeps no traffic pictures in memory
    for a, n in (("A", 1), ("B", 2), ("C", 1)):
        tr = log.aircraft[a].traffic
        assert [t.intents_known for t in tr] == [0] + [n] * (steps - 1)
        assert [t.known for t in tr] == [n] * steps
    # the intents change nothing of the flight: the run without them is this one
    monkeypatch.undo()
    monkeypatch.setattr(MavEncoder, "intent", lambda self, it: b"")
    plain = run(sc, steps=steps, key=KEY)
    for r, p in zip(recs, plain, strict=True):
        assert np.array_equal(r.states, p.states) and np.array_equal(r.u, p.u)


class Tamper(InProcessBus):
    """The run's bus, with a hand in the world's state payloads: ``edit(key, frames)``
    returns the frames to deliver instead."""

    def __init__(self, edit) -> None:  # noqa: ANN001
        super().__init__()
        self.edit = edit

    def publish(self, key: str, payload: bytes) -> None:
        if "/mav/" in key and key.endswith("/state"):
            frames = split_frames(payload)
            assert frames is not None
            payload = b"".join(self.edit(key, frames))
        super().publish(key, payload)


def _msgid(f: bytes) -> int:
    return int.from_bytes(f[7:10], "little")  # MAVLink 2 header


def _is_intent_of(f: bytes, sysid: int) -> bool:
    return f[5] == sysid and _msgid(f) in (
        M.MAVLINK_MSG_ID_TWFLEET_INTENT,
        M.MAVLINK_MSG_ID_TWFLEET_INTENT_PATH,
    )


def test_forged_intents_are_dropped_counted_and_change_nothing(monkeypatch) -> None:
    """In A's state payloads, B's intent (4 frames): step 1 one path frame re-signed with
    another key (bad_signature, the other 3 bad_intent); step 2 a whole intent claiming B
    from another system, signed with the run key (4 wrong_source; B's own still holds); step 3
    a path frame removed (the other 3 bad_intent). On B's command key a forged intent of
    another system (the world's wrong_source: forwarded to nobody). Nothing else changes."""
    sc = _line()
    spy_clean = Spy(monkeypatch)
    clean = run(sc, steps=5, key=KEY)
    clean_pics = dict(spy_clean.pictures)
    monkeypatch.undo()
    b_sys = system_ids(1)
    forger = MavEncoder(*b_sys, bytes(32 * [7]), link_id=1)
    spoof = MavEncoder(200, 1, KEY, link_id=1)
    injected = {"world": 0}

    def edit(key: str, frames: list[bytes]) -> list[bytes]:
        if "/mav/A/" not in key:
            return frames
        k = MavDecoder(KEY).decode(frames[-1])[0].step  # the payload's state
        ours = [i for i, f in enumerate(frames) if _is_intent_of(f, b_sys[0])]
        if k == 1:
            assert len(ours) == 1 + math.ceil(13 / INTENT_CHUNK)
            sent = spy.steps["B"][0]
            b, two = horizon_bounds(sent.mpc.h, len(sent.predicted))
            it = Intent(icao_address("B"), 0, 0.0, 2.0, sent.predicted, b, two, None)
            frames[ours[2]] = split_frames(forger.intent(it))[2]
        elif k == 2:
            fake = clean_pics["A"][2][1][icao_address("B")]  # B's own of step 1, as B sent it
            frames[-1:-1] = split_frames(spoof.intent(fake))
        elif k == 3:
            del frames[ours[1]]
        return frames

    spy = Spy(monkeypatch)
    bus = Tamper(edit)

    def inject(key: str, payload: bytes) -> None:
        from logs import schema as S

        k = S.Clock.FromString(payload).step
        if k == 2:
            frames = spoof.intent(clean_pics["A"][2][1][icao_address("B")])
            injected["world"] += len(split_frames(frames))
            bus.publish("twfleet/bad/mav/B/command", frames)

    bus.subscribe("twfleet/bad/clock", inject)
    with recording_for(sc, "bad", bus=bus) as rec:  # the payloads on the bus, to be edited
        recs = run(sc, steps=5, recording=rec, key=KEY, payloads=True)
    for a, b in zip(clean, recs, strict=True):  # the flight: unchanged
        assert np.array_equal(a.states, b.states) and np.array_equal(a.u, b.u)
    b_icao = icao_address("B")
    pics = spy.pictures["A"]
    dropped = [{r: c[r] for r in ("bad_signature", "wrong_source", "bad_intent")} for *_, c in pics]
    n = 1 + math.ceil(13 / INTENT_CHUNK)  # B's intent: M = 13, 4 frames
    assert dropped[1] == {"bad_signature": 1, "wrong_source": 0, "bad_intent": n - 1}
    assert dropped[2] == {"bad_signature": 1, "wrong_source": n, "bad_intent": n - 1}
    assert dropped[3] == {"bad_signature": 1, "wrong_source": n, "bad_intent": 2 * (n - 1)}
    assert [b_icao in p[1] for p in pics[1:5]] == [False, True, False, True]
    # everything else A holds, and every other receiver's picture, is the clean run's
    for a in LINE_AC:
        for (k, got, counts), (k0, want, counts0) in zip(
            spy.pictures[a], clean_pics[a], strict=True
        ):
            assert k == k0
            if a == "A":
                want = {i: v for i, v in want.items() if not (i == b_icao and k in (1, 3))}
            else:
                assert counts == counts0
            assert got == want, (a, k)
    doc_world = rec.log().world_report
    assert doc_world["wrong_source"] == injected["world"] == n
    assert doc_world["bad_intent"] == 0
    assert rec.log().aircraft["A"].report["bad_intent"] == 2 * (n - 1)


# ---------------------------------------------------------------------------------------------
# in-process and processes: the same intents


def _forwarded(bus, run_id: str, got: dict) -> None:  # noqa: ANN001
    """Collect the intents the world forwards: (receiver, step) -> {icao: Intent}."""
    decs: dict[str, MavDecoder] = {}

    def on_state(key: str, payload: bytes) -> None:
        rx = key.split("/")[3]
        msgs = decs.setdefault(rx, MavDecoder(KEY)).decode(payload)
        state = [m for m in msgs if m.get_msgId() == M.MAVLINK_MSG_ID_TWFLEET_STATE]
        by: dict[int, list] = defaultdict(list)
        for m in msgs:
            if m.get_msgId() in (
                M.MAVLINK_MSG_ID_TWFLEET_INTENT,
                M.MAVLINK_MSG_ID_TWFLEET_INTENT_PATH,
            ):
                by[m.icao_address].append(m)
        out = {}
        for icao, ms in by.items():
            head = [m for m in ms if m.get_msgId() == M.MAVLINK_MSG_ID_TWFLEET_INTENT]
            out[icao] = assemble_intent(head[0], [m for m in ms if m is not head[0]], Intent)
        got[(rx, state[0].step)] = out

    bus.subscribe(f"twfleet/{run_id}/mav/*/state", on_state)


def test_processes_mode_forwards_and_keeps_the_same_intents(tmp_path: Path) -> None:
    from comms.zenoh_bus import ZenohBus, free_tcp_port
    from fleet.run.prepare import prepare
    from fleet.run.processes import ProcessesHost
    from fleet.run.session import fly

    sc = _line()
    steps = 4
    inproc: dict = {}
    bus = InProcessBus()
    _forwarded(bus, "ip", inproc)
    with recording_for(sc, "ip", bus=bus, path=tmp_path / "ip.mcap") as rec:
        run(sc, steps=steps, recording=rec, key=KEY, payloads=True)  # forwarded on the bus
    with recording_for(sc, "sh", path=tmp_path / "sh.mcap") as rec_s:
        run(sc, steps=steps, recording=rec_s, key=KEY)  # the host's table, decoded once
    procs: dict = {}
    zbus = ZenohBus(listen=[f"tcp/127.0.0.1:{free_tcp_port()}"])
    try:
        _forwarded(zbus, "pr", procs)
        prep = prepare(sc, steps)
        with tempfile.TemporaryDirectory() as d:
            host = ProcessesHost(Path(d) / "agents", key=KEY, timeout_s=60.0)
            with prep.recording("pr", bus=zbus, path=tmp_path / "pr.mcap") as rec_p:
                world = fly(prep, host, rec_p)
    finally:
        zbus.close()
    from logs.reader import read_run

    log_i, log_p = read_run(tmp_path / "ip.mcap"), read_run(tmp_path / "pr.mcap")
    log_s = read_run(tmp_path / "sh.mcap")
    assert not world.lost
    assert sorted(procs) == sorted(inproc) and len(inproc) == 3 * (steps + 1)
    assert sum(len(v) for v in inproc.values()) == 4 * (steps - 1)  # A-B, B-A, B-C, C-B
    assert procs == inproc  # the same intents, to the same receivers, at the same steps
    for a in LINE_AC:  # and every agent kept them all
        ti, tp = log_i.aircraft[a].traffic, log_p.aircraft[a].traffic
        want = [0] + [len(NEIGHBOURS[a])] * (steps - 1)
        assert [t.intents_known for t in ti] == [t.intents_known for t in tp] == want
        ri, rp = log_i.aircraft[a].report, log_p.aircraft[a].report
        assert {**ri, "telemetry_published": 0} == {**rp, "telemetry_published": 0}
        assert np.array_equal(log_i.aircraft[a].state, log_p.aircraft[a].state)
        shared = log_s.aircraft[a]
        assert [t.intents_known for t in shared.traffic] == want
        assert {**shared.report, "telemetry_published": 0} == {**ri, "telemetry_published": 0}
        assert np.array_equal(shared.state, log_i.aircraft[a].state)


# ---------------------------------------------------------------------------------------------
# a step's traffic decoded once per process (the workers' host) equals each payload parsed whole


ORIGIN = (45.0, 9.0, 0.0)


def _step_frames(n: int, edit=None):  # noqa: ANN001, ANN202
    """Aircraft 1..n's ADSB_VEHICLE (world, link 0) and intent frames (agents, link 1) of a
    step, as StepTraffic holds them; ``edit(j, frames)`` changes aircraft j's intent frames."""
    from comms.mavlink.codec import aircraft_frames
    from fleet.run.node import AGENT_LINK

    adsb, intents = {}, {}
    for j in range(1, n + 1):
        state = np.array([3e4 * j, -2e4 * j, 6e3 + 300 * j, 230.0, 0.3 * j, 0.0, 1.5e5])
        world = MavEncoder(*system_ids(j), KEY, link_id=0)
        adsb[j] = aircraft_frames(world, f"AC{j}", 4.0, state, np.zeros(3), 0.5, 0.0, 0.0,
                                  ORIGIN)[1]  # fmt: skip
        it = dataclasses.replace(_intent(13, j % 2 == 0, seed=j), icao=icao_address(f"AC{j}"))
        frames = split_frames(MavEncoder(*system_ids(j), KEY, link_id=AGENT_LINK).intent(it))
        if edit is not None:
            frames = edit(j, frames)
        if frames:
            intents[j] = b"".join(frames)
    return adsb, intents


def _intake_node(own: int):  # noqa: ANN202
    from comms.mavlink.codec import FrameCache
    from fleet.run.node import AgentNode

    return AgentNode(
        None, aircraft_id=f"AC{own}", index=own, bus=InProcessBus(), run_id="r",
        origin=ORIGIN, model="simple", key=KEY, frame_cache=FrameCache(KEY),
    )  # fmt: skip


def _forged_path(j: int, frames: list[bytes]) -> list[bytes]:
    if j == 2:  # a path frame re-signed with another key
        it = dataclasses.replace(_intent(13, True, seed=2), icao=icao_address("AC2"))
        frames[1] = split_frames(MavEncoder(*system_ids(2), bytes(32 * [7]), 1).intent(it))[1]
    return frames


def _claims_another(j: int, frames: list[bytes]) -> list[bytes]:
    if j == 3:  # AC3's agent sends an intent claiming AC1
        it = dataclasses.replace(_intent(13, False, seed=3), icao=icao_address("AC1"))
        return split_frames(MavEncoder(*system_ids(3), KEY, 1).intent(it))
    return frames


@pytest.mark.parametrize(
    "edit",
    [None, _forged_path, _claims_another, lambda j, f: f[:-1] if j == 1 else f,
     lambda j, f: f[:1] + f if j == 4 else f],
    ids=["clean", "bad-signature", "claims-another", "truncated", "repeated"],
)  # fmt: skip
def test_a_step_decoded_once_per_process_gives_each_agent_its_payloads_picture(edit) -> None:
    """shared_traffic + AgentNode.take_step (the workers' path) leave each receiver with the
    traffic, intents and decoder counts that parsing its whole payload gives (_on_state),
    forged and broken intents included: per receiver the aircraft in its range."""
    from fleet.run.lockstep import StepTraffic
    from fleet.run.node import END, shared_traffic

    adsb, intents = _step_frames(5, edit)
    step = StepTraffic(adsb, intents, [])
    table = shared_traffic(step, MavDecoder(KEY), ORIGIN)
    if edit is None:
        assert all(e is not None and e.intent is not None for e in table.entries)
    drops = 0
    for own, others in [(6, [1, 2, 3, 4, 5]), (7, [2, 4]), (8, [1, 3, 5]), (9, [])]:
        state = MavEncoder(*system_ids(own), KEY, link_id=0).state(END, 0.0, np.zeros(7))
        whole, shared = _intake_node(own), _intake_node(own)
        row = (f"AC{own}", others, state)
        whole._on_state(whole._state_key, step.payload(row))
        shared.take_step(table, others, state, lambda r=row: step.payload(r))
        assert whole.ended.is_set() and shared.ended.is_set()
        assert list(shared.traffic) == list(whole.traffic) == [icao_address(f"AC{j}")
                                                               for j in others]  # fmt: skip
        for a, (r, p) in whole.traffic.items():
            assert shared.traffic[a][0] == r and np.array_equal(shared.traffic[a][1], p)
        assert shared.intents == whole.intents
        assert shared.dec.counts.as_dict() == whole.dec.counts.as_dict()
        pw, ps = whole._picture(), shared._picture()
        assert list(ps.keys) == list(pw.keys) and np.array_equal(ps.positions, pw.positions)
        assert np.array_equal(ps.velocities, pw.velocities)
        idx = np.arange(len(ps.keys), dtype=np.intp)
        t0 = next(iter(shared.intents.values())).times[0] if shared.intents else 0.0
        assert pw.paths is None  # made from its intents; the table's rows where it has them
        assert (ps.paths is not None) == (shared._shared is not None and len(idx) > 0)
        for t_now in (t0, t0 + 0.5) if len(idx) else ():  # the intents' grid, and off it
            tt = t_now + 2.0 * np.arange(151)
            direct = expected_paths([pw.make(int(j)) for j in idx], tt, t_now)
            got = ps.expected(idx, [ps.make(int(j)) for j in idx], tt, t_now)
            assert np.array_equal(got, direct)
            back = idx[::-1]  # again, in another order: the table's rows as kept
            got = ps.expected(back, [ps.make(int(j)) for j in back], tt, t_now)
            assert np.array_equal(got, direct[::-1])
        if edit is None and others:
            assert len(shared.intents) == len(others)  # every intent whole
        drops += whole.dec.counts.total_dropped
    assert (drops == 0) == (edit is None)  # each broken intent is dropped by its receivers


def test_intents_judged_ahead_give_the_same_table_from_the_cache() -> None:
    """prejudge (a worker, while it waits) decodes each agent's command payload into the
    FrameCache and judges its intent there; the next step's shared_traffic then takes both
    from the cache: the same table as decoding and judging it then, every intent frame a
    cache hit and every intent the memo's."""
    from comms.mavlink.codec import FrameCache, aircraft_frames
    from fleet.run.lockstep import StepTraffic
    from fleet.run.node import AGENT_LINK, prejudge, shared_traffic

    adsb, intents, payloads = {}, {}, []
    for j in range(1, 5):
        state = np.array([3e4 * j, -2e4 * j, 6e3 + 300 * j, 230.0, 0.3 * j, 0.0, 1.5e5])
        world = MavEncoder(*system_ids(j), KEY, link_id=0)
        adsb[j] = aircraft_frames(world, f"AC{j}", 4.0, state, np.zeros(3), 0.5, 0.0, 0.0,
                                  ORIGIN)[1]  # fmt: skip
        agent = MavEncoder(*system_ids(j), KEY, link_id=AGENT_LINK)
        it = dataclasses.replace(_intent(13, j % 2 == 0, seed=j), icao=icao_address(f"AC{j}"))
        intents[j] = agent.intent(it)
        payloads.append(intents[j] + agent.command(it.step, np.zeros(4), np.zeros(3), 0))
    step = StepTraffic(adsb, intents, [])
    now = shared_traffic(step, MavDecoder(KEY, FrameCache(KEY)), ORIGIN)
    cache = FrameCache(KEY)
    ahead = MavDecoder(KEY, cache)
    for p in payloads:
        prejudge(p, ahead)
    memo = dict(cache.table("judged"))
    assert len(memo) == 4 and all(v[2] is not None for v in memo.values())
    hits = cache.hits
    later = shared_traffic(step, MavDecoder(KEY, cache), ORIGIN)
    n_intent_frames = sum(len(split_frames(b)) for b in intents.values())
    assert cache.hits - hits == n_intent_frames  # every intent frame from the cache
    assert {id(v[2]) for v in memo.values()} == {id(e.intent) for e in later.entries}
    for a, b in zip(now.entries, later.entries, strict=True):
        assert a.intent == b.intent and a.report == b.report and (a.frames, a.bad) == (
            b.frames, b.bad)  # fmt: skip
    assert np.array_equal(now.pos, later.pos) and np.array_equal(now.span, later.span)
