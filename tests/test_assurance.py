"""Separation assurance between two cooperative aircraft (agents.avoidance): the half-space a
pair keeps is one plane (the intruder's broadcast resolution is joined or adopted, -n), and
the re-plan from the state through the remaining TWs (agents.trajectory.replan)."""

from __future__ import annotations

import numpy as np
import pytest

from agents.avoidance import (
    Conflict,
    Minima,
    OtherAircraft,
    Resolution,
    SeparationAssurance,
    TheirResolution,
    expected_paths,
    half_space_normal,
)
from agents.params import preset
from agents.trajectory import TW, PlanError, design_limits, plan
from agents.trajectory.replan import replan

TS, M = 2.0, 20
EAST = np.array([200.0, 0.0, 0.0])


def _straight(p0: np.ndarray, v: np.ndarray, t0: float = 0.0):  # noqa: ANN202
    return lambda tt: p0[None] + (np.asarray(tt) - t0)[:, None] * v[None]


def _assurance(key: str = "AC2") -> SeparationAssurance:
    return SeparationAssurance("mpc", Minima(), key, M, TS)


def test_a_resolution_broadcast_against_it_is_joined_on_the_other_side():
    """Nothing to detect on its own (the other flies 50 km to the north, parallel), yet its
    intent resolves against this aircraft: this one keeps to the other side (-n) of the same
    plane over the same window, its rows at the window's horizon steps."""
    own_p = np.array([0.0, 0.0, 8000.0])
    other = OtherAircraft("AC1", own_p + [0.0, 50e3, 0.0], EAST,
                          resolving=TheirResolution(0.0, np.array([0.0, 1.0, 0.0]),
                                                    (10.0, 30.0), (25e3, 10.0, -2.0)))  # fmt: skip
    sa = _assurance()
    out = sa.step(0.0, own_p, EAST, _straight(own_p, EAST), [other])
    assert out.conflicts == []
    assert [k for k, _ in out.events] == ["resolution_started"]
    assert "joined" in out.events[0][1]
    np.testing.assert_array_equal(sa.active["AC1"].normal, [0.0, -1.0, 0.0])
    assert sa.active["AC1"].window == (10.0, 30.0)
    # the rows: at the steps whose times t + (s + 1) Ts fall in [t_in - Ts, t_out + Ts]
    np.testing.assert_array_equal(out.rows.steps, np.arange(3, 16))
    assert np.all(out.rows.normals == [0.0, -1.0, 0.0])
    # its plane is the sender's, from the other side: -y >= -(25 km + 10 m/s (tau + 2 s)) +
    # half the minimum grown by 5 % (the sender's intent gives no bound)
    tau = TS * (out.rows.steps + 1)
    np.testing.assert_allclose(out.rows.offsets, -(25e3 + 10.0 * (tau + 2.0)) + 0.5 * 9260 * 1.05)
    assert [(k, t0, w, pl) for k, t0, w, _, pl in out.resolving] == [
        ("AC1", 0.0, (10.0, 30.0), (-25020.0, -10.0))
    ]


def _head_on(t: float, own_x: float, other_x: float) -> tuple:
    own_p = np.array([own_x, 0.0, 8000.0])
    return own_p, OtherAircraft("AC1", np.array([other_x, 0.0, 8000.0]), -EAST)


@pytest.mark.parametrize(("t_theirs", "their_key", "adopts"),
                         [(-2.0, "AC1", True), (0.0, "AC1", True), (0.0, "AC3", False),
                          (2.0, "AC1", False)])  # fmt: skip
def test_the_leading_resolution_of_a_pair_gives_its_normal(t_theirs, their_key, adopts):
    """Head-on, 60 km apart: this one starts its own resolution; the other's broadcast one is
    adopted (-n) when it began first, or at the same time with the smaller key."""
    sa = _assurance("AC2")
    own_p, other = _head_on(0.0, 0.0, 60e3)
    other = OtherAircraft(their_key, other.position, other.velocity)
    out = sa.step(0.0, own_p, EAST, _straight(own_p, EAST), [other])
    assert [k for k, _ in out.events if k.startswith("resolution")] == ["resolution_started"]
    mine = sa.active[their_key].normal.copy()
    assert mine[2] == 0.0 and abs(np.hypot(*mine[:2]) - 1) < 1e-12
    theirs = np.array([0.6, 0.8, 0.0])
    p1 = own_p + TS * EAST
    other1 = OtherAircraft(their_key, other.position - TS * EAST, -EAST,
                           resolving=TheirResolution(t_theirs, theirs, (100.0, 200.0)))  # fmt: skip
    out = sa.step(TS, p1, EAST, _straight(own_p, EAST), [other1])
    adopted = [d for k, d in out.events if k == "resolution_adopted"]
    if adopts:
        assert len(adopted) == 1
        np.testing.assert_array_equal(sa.active[their_key].normal, -theirs)
    else:
        assert adopted == []
        np.testing.assert_array_equal(sa.active[their_key].normal, mine)
    assert sa.active[their_key].window[1] >= 200.0  # the pair's window: both of theirs


def test_the_normal_is_antisymmetric():
    """Each rule of half_space_normal changes sign with the roles (module docstring)."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        r = rng.normal(0, 4000, 3) * rng.choice([0.0, 1.0], 3)
        va, vb = rng.normal(0, 200, 3), rng.normal(0, 200, 3)
        order = bool(rng.integers(2))
        na, ka = half_space_normal(r, va, vb, "AC1", "AC2", 9260.0, 304.8, order)
        nb, kb = half_space_normal(-r, vb, va, "AC2", "AC1", 9260.0, 304.8, order)
        assert ka == kb
        np.testing.assert_allclose(na, -nb, atol=1e-12)
    n, vertical = half_space_normal(np.array([0.0, 0, 400.0]), EAST, -EAST, "a", "b", 9260, 304.8)
    assert vertical and n.tolist() == [0.0, 0.0, 1.0]
    n, vertical = half_space_normal(np.array([0.0, 0, 400.0]), EAST, -EAST, "a", "b", 9260, 304.8,
                                    level_order=False)  # fmt: skip
    assert not vertical and n[1] < -0.99  # head-on: turn right (east-bound: to the south)


def _plan():  # noqa: ANN202
    p = preset("thesis-sim2")
    lim = design_limits(p, 780 / 3.6)
    v = 780 / 3.6
    tws = [TW(np.array([0.0, 0.0, 8000.0]), 0.0), TW(np.array([v * 300, 0.0, 8000.0]), 300.0),
           TW(np.array([v * 600, 0.0, 8000.0]), 600.0),
           TW(np.array([v * 900, 20e3, 8000.0]), 900.0)]  # fmt: skip
    return tws, plan(tws, lim, 0.0)


def test_a_replan_starts_at_the_state_and_crosses_the_remaining_tws_on_time():
    tws, traj = _plan()
    pos = traj.track(np.array([100.0]))[0][0] + [-2000.0, 3000.0, 0.0]  # lagging, 3 km left
    new, index = replan(tws, traj, 100.0, pos, np.array([210.0, -10.0, 0.0]), 30.0)
    assert index == [2, 3, 4]
    np.testing.assert_allclose(new.track(np.array([100.0]))[0][0], pos, atol=1e-6)
    for i in index:
        np.testing.assert_allclose(new.track(np.array([tws[i - 1].t_s]))[0][0],
                                   tws[i - 1].position, atol=1e-3)  # fmt: skip
    assert new.limits is traj.limits


def test_a_tw_out_of_reach_is_left_out_and_none_left_is_an_error():
    tws, traj = _plan()
    pos = traj.track(np.array([250.0]))[0][0] - [5e3, 0.0, 0.0]  # 5 km behind, 50 s to go
    new, index = replan(tws, traj, 250.0, pos, EAST, 30.0)
    assert index == [3, 4]  # TW 2 cannot be reached by its time: missed, the others met
    np.testing.assert_allclose(new.track(np.array([600.0]))[0][0], tws[2].position, atol=1e-3)
    with pytest.raises(PlanError, match="no TW left"):
        replan(tws, traj, 880.0, pos, EAST, 30.0)


@pytest.mark.parametrize(("kept", "vertical"), [(None, True), ([[0.0, 0.0, -1.0]], False)])
def test_a_vertical_half_space_that_would_squeeze_the_intruder_turns_horizontal(kept, vertical):
    """Head-on with the other 300 m above: vertical (this one below, it above), unless its
    intent shows it already keeps below a third aircraft; then horizontal (head-on: to the
    right, south for this east-bound one)."""
    own_p = np.array([0.0, 0.0, 8000.0])
    other = OtherAircraft("AC1", np.array([60e3, 0.0, 8300.0]), -EAST,
                          kept=None if kept is None else np.array(kept))  # fmt: skip
    _assert_below_or_right(own_p, other, vertical)


def _assert_below_or_right(own_p: np.ndarray, other: OtherAircraft, vertical: bool) -> None:
    """East-bound AC2 against ``other``: below it (vertical), or to the south (head-on, right)."""
    sa = _assurance("AC2")
    sa.step(0.0, own_p, EAST, _straight(own_p, EAST), [other])
    r = sa.active["AC1"]
    assert r.vertical is vertical
    if vertical:
        assert r.normal.tolist() == [0.0, 0.0, -1.0]
    else:
        assert r.normal[2] == 0.0 and r.normal[1] < -0.99


def test_no_vertical_half_space_against_the_order_the_two_are_in_now():
    """Head-on, the other's intent 300 m above the own plan all along, yet its ADS-B state
    shows it 300 m below the own aircraft now (off its plan): a vertical half-space in the
    plans' order would make the two swap levels through each other; horizontal instead. In
    the plans' order now too, vertical (this one below)."""
    own_p = np.array([0.0, 0.0, 8000.0])
    pt = TS * np.arange(M)
    for z_now, vertical in ((7700.0, False), (8300.0, True)):
        path = np.array([60e3, 0.0, 8300.0])[None] - pt[:, None] * EAST[None]
        other = OtherAircraft("AC1", np.array([60e3, 0.0, z_now]), -EAST, path_t=pt, path=path)
        _assert_below_or_right(own_p, other, vertical)


def test_an_expected_path_goes_to_a_tw_it_can_no_longer_meet_straight_on():
    """The next TW 5 km off the end of the intent and due 2 s after it (2500 m/s to meet it):
    the expected path goes straight on at the intent's last velocity, in the vectorized
    detection (expected_paths) as in OtherAircraft.positions; a TW it can meet is flown to."""
    t_now = 10.0
    pt = t_now + TS * np.arange(M)  # the lockstep's grid: the intent of the last step
    pp = np.zeros(3) + (pt - t_now)[:, None] * EAST
    tt = t_now + TS * np.arange(151)
    end = pp[-1]
    far = OtherAircraft("AC1", pp[0], EAST, path_t=pt, path=pp,
                        next_tw=(pt[-1] + 2.0, end + [0.0, 5e3, 0.0]))  # fmt: skip
    near = OtherAircraft("AC3", pp[0], EAST, path_t=pt, path=pp,
                         next_tw=(pt[-1] + 100.0, end + [2e4, 2e3, 0.0]))  # fmt: skip
    got = far.positions(tt, t_now)
    assert np.allclose(got, np.zeros(3) + (tt - t_now)[:, None] * EAST)
    to_tw = near.positions(tt, t_now)
    i = int(np.flatnonzero(np.isclose(tt, pt[-1] + 100.0))[0])
    assert np.allclose(to_tw[i], end + [2e4, 2e3, 0.0])
    both = expected_paths([far, near], tt, t_now)
    assert np.allclose(both[0], got) and np.allclose(both[1], to_tw)


def test_each_expected_path_is_the_same_made_alone_or_among_others():
    """expected_paths row by row: the same bits alone as among intents of other horizons, of
    other grids and without intent, in any order (a process keeps each aircraft's row for
    every receiver of a step: fleet.run.node.SharedTable.expected), and each row what
    OtherAircraft.positions gives."""
    rng = np.random.default_rng(5)
    t_now = 10.0
    tt = t_now + TS * np.arange(151)
    others = []
    for k, (m, shift) in enumerate([(20, 0.0), (20, 0.0), (12, 0.0), (20, 0.0), (12, 0.0),
                                    (5, 0.0), (20, 1.0)]):  # fmt: skip
        pt = t_now + shift + TS * np.arange(m)
        v = EAST + rng.normal(0.0, 20.0, 3)
        pp = rng.normal(0.0, 1e4, 3) + (pt - t_now)[:, None] * v
        tw = None if k % 3 == 0 else (pt[-1] + rng.uniform(2.0, 200.0),
                                      pp[-1] + rng.normal(0.0, 1e4, 3))  # fmt: skip
        others.append(OtherAircraft(f"AC{k}", pp[0] + 1.0, v, path_t=pt, path=pp, next_tw=tw))
    others.append(OtherAircraft("AC9", np.array([1e3, 2e3, 9e3]), EAST))
    together = expected_paths(others, tt, t_now)
    assert np.array_equal(expected_paths(others[::-1], tt, t_now), together[::-1])
    for j, o in enumerate(others):
        assert np.array_equal(expected_paths([o], tt, t_now)[0], together[j])
        assert np.allclose(together[j], o.positions(tt, t_now), rtol=0.0, atol=1e-6)


def test_the_rows_hold_over_the_states_window_and_a_kept_level_from_now():
    """The rows' window: the conflict's joined with the ADS-B states' (they meet before the
    plans would); a vertical half-space whose order the two keep now holds from now on."""
    sa = _assurance()
    c = Conflict("AC1", 100.0, 200.0, 150.0, 0.0, "intent")
    state = Conflict("AC1", 60.0, 90.0, 70.0, 0.0, "state")
    sa.active["AC1"] = Resolution("AC1", np.array([0.0, 0.0, 1.0]), True, 0.0, (100.0, 200.0))
    assert sa._window(c, None, 10.0, 400.0).t_in == 10.0  # above it, as n says: from now
    assert sa._window(c, None, 10.0, -400.0).t_in == 100.0  # not in that order yet
    sa.active["AC1"] = Resolution("AC1", np.array([1.0, 0.0, 0.0]), False, 0.0, (100.0, 200.0))
    w = sa._window(c, state, 10.0, 400.0)
    assert (w.t_in, w.t_out) == (60.0, 200.0)


def test_reach_masks_of_many_own_aircraft_are_each_ones_own_and_the_straight_lines_closest():
    """reach_masks for 30 own aircraft against 80 others: each row is that own aircraft's
    alone, bit for bit (a host asks it for all its agents at once), a subset of the
    others gives the same columns, and without the vertical test a pair is near exactly when
    its straight lines come within r_m in [0, lookahead] (sampled every 0.1 s; pairs within
    5 m of r_m left out)."""
    from agents.avoidance import reach_masks

    def reach_mask(p0, v0, p, v, r, lookahead, vr, own_z, span):  # noqa: ANN001, ANN202
        return reach_masks(p0[None], v0[None], p, v, r, lookahead, vr, np.array([own_z]), span)[0]

    rng = np.random.default_rng(4)
    own_p = rng.uniform(-60e3, 60e3, (30, 3)) * [1, 1, 0.05] + [0, 0, 9e3]
    own_v = rng.normal(0, 150, (30, 3)) * [1, 1, 0.02]
    p = rng.uniform(-60e3, 60e3, (80, 3)) * [1, 1, 0.05] + [0, 0, 9e3]
    v = rng.normal(0, 150, (80, 3)) * [1, 1, 0.02]
    own_z = np.sort(own_p[:, 2, None] + rng.normal(0, 300, (30, 2)), axis=1)
    span = np.sort(p[:, 2, None] + rng.normal(0, 300, (80, 2)), axis=1)
    span[::7] = np.nan  # no intent
    args = (29.26e3, 300.0, 704.8)
    every = reach_masks(own_p, own_v, p, v, *args, own_z, span)
    assert every.shape == (30, 80) and 0 < every.sum() < every.size
    cols = np.arange(5, 61, 3)
    for a in range(30):
        np.testing.assert_array_equal(
            every[a], reach_mask(own_p[a], own_v[a], p, v, *args, tuple(own_z[a]), span)
        )
        np.testing.assert_array_equal(
            every[a, cols],
            reach_mask(own_p[a], own_v[a], p[cols], v[cols], *args, tuple(own_z[a]), span[cols]),
        )
    flat = reach_masks(own_p, own_v, p, v, args[0], args[1])
    tt = np.arange(0.0, 300.0 + 1e-9, 0.1)
    d = np.hypot(
        *(
            (p - own_p[:, None])[..., None, 0:2]
            + tt[:, None] * (v - own_v[:, None])[..., None, 0:2]
        ).transpose(3, 0, 1, 2)
    )
    closest = d.min(axis=2)  # (30, 80)
    clear = np.abs(closest - args[0]) > 5.0
    np.testing.assert_array_equal(flat[clear], (closest < args[0])[clear])
    assert not np.any(every & ~flat)  # the vertical test only takes candidates away


def test_own_detections_of_many_aircraft_are_each_ones_own():
    """own_detections (the state-based test of a host's agents in one pass): each aircraft's
    Detection is state_based_own's of it alone, bit for bit, with an aircraft of no
    candidates among them; conflicts are found."""
    from agents.avoidance import own_detections
    from agents.detection import state_based_own

    rng = np.random.default_rng(8)
    own_states, states = [], []
    for n in (5, 0, 9, 3, 12):
        p0, v0 = rng.uniform(-20e3, 20e3, 3) * [1, 1, 0.02], rng.normal(0, 200, 3) * [1, 1, 0]
        p, v = p0 + rng.normal(0, 15e3, (n, 3)) * [1, 1, 0.02], rng.normal(0, 200, (n, 3))
        own_states.append((p0, v0))
        states.append((p, v * [1, 1, 0.01]))
    got = own_detections(own_states, states, 9260.0, 304.8, 300.0)
    hits = 0
    for a, det in enumerate(got):
        want = state_based_own(*own_states[a], *states[a], 9260.0, 304.8, 300.0)
        for f in ("pairs", "t_cpa", "d_cpa", "t_in", "t_out"):
            np.testing.assert_array_equal(getattr(det, f), getattr(want, f))
        hits += len(want.pairs)
    assert len(got[1].pairs) == 0 and hits >= 3


def _closing(own_z: float, other_z: float, key: str = "AC2", other_key: str = "AC1") -> tuple:
    """Head-on on the ADS-B states, 20 km apart at 400 m/s: a state-based conflict 27 s
    ahead; the own plan turns north (clear of the other: no intent-based conflict)."""
    own_p = np.array([0.0, 0.0, own_z])
    other = OtherAircraft(other_key, np.array([20e3, 0.0, other_z]), -EAST)
    return _assurance(key), own_p, other, _straight(own_p, np.array([0.0, 200.0, 0.0]))


LEVELS = [
    (8000.0, 8100.0, "AC2", False),
    (8100.0, 8000.0, "AC2", True),
    (8005.0, 8000.0, "AC2", False),
    (8000.0, 8005.0, "AC1", True),
]


@pytest.mark.parametrize(("own_z", "other_z", "key", "up"), LEVELS)
def test_a_state_based_conflict_under_a_minute_ahead_escapes_vertically(own_z, other_z, key, up):
    """Not on the plans at all, the ADS-B states meet 27 s ahead: a resolution starts from the
    states, vertical in the order the two are in now (within ESCAPE_TIE_M of each other the
    smaller key goes up), its plane through the states' midpoint, level, its rows from now:
    the own side of it, half the grown minimum away (the other gives no bound)."""
    other_key = "AC1" if key == "AC2" else "AC2"
    sa, own_p, other, plan = _closing(own_z, other_z, key, other_key)
    out = sa.step(0.0, own_p, EAST, plan, [other])
    assert [c.method for c in out.conflicts] == ["state"]
    started = [d for k, d in out.events if k == "resolution_started"]
    assert len(started) == 1 and "vertical" in started[0] and "escape, in 27 s" in started[0]
    n = sa.active[other_key].normal
    assert n.tolist() == [0.0, 0.0, 1.0 if up else -1.0]
    np.testing.assert_array_equal(out.rows.steps[:M], np.arange(M))  # from now on
    mid = 0.5 * (own_z + other_z)
    need = 0.5 * 304.8 * 1.05
    np.testing.assert_allclose(out.rows.offsets, n[2] * mid + need)
    assert out.resolving[0][4] == (pytest.approx(n[2] * mid), 0.0)
    # the other aircraft, from its side, finds the other side of the same plane
    p_b = np.array([20e3, 0.0, other_z])
    sb = _assurance(other_key)
    sb.step(0.0, p_b, -EAST, _straight(p_b, np.array([0.0, -200.0, 0.0])),
            [OtherAircraft(key, own_p, EAST)])  # fmt: skip
    assert sb.active[key].normal.tolist() == (-n).tolist()


def test_a_resolution_whose_rows_are_met_is_not_escaped_until_they_fall_short():
    """A horizontal resolution of the same pair whose half-spaces the program meets is left
    alone though the states meet 27 s ahead (its turns keep them apart); short by over
    ESCAPE_SHORT_M for ESCAPE_SHORT_STEPS steps in a row, it turns vertical (adopted)."""
    from agents.avoidance import ESCAPE_SHORT_M, ESCAPE_SHORT_STEPS

    sa, own_p, other, plan = _closing(8000.0, 8100.0)
    sa.active["AC1"] = Resolution("AC1", np.array([0.0, -1.0, 0.0]), False, -10.0, (20.0, 40.0),
                                  other)  # fmt: skip
    for k in range(ESCAPE_SHORT_STEPS + 2):  # short after each step but the first
        out = sa.step(0.0, own_p, EAST, plan, [other])
        escaped = k == ESCAPE_SHORT_STEPS + 1
        assert sa.active["AC1"].vertical == escaped, k
        assert escaped == any(kind == "resolution_adopted" and "escape" in d
                              for kind, d in out.events)  # fmt: skip
        sa.note_slack(np.full(len(out.rows.steps), ESCAPE_SHORT_M + (1.0 if k else -1.0)))
        if k == 0:  # met: no trend
            assert sa._short == {}
    assert sa.active["AC1"].normal.tolist() == [0.0, 0.0, -1.0]
