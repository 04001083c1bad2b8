"""agents.detection: an agent's own-pair detection (state_based_own, intent_based_own) gives
what the fleet-wide functions give the pairs holding its aircraft, on head-on, crossing,
overtaking and climbing encounters; hand-computed head-on values; the analysis re-exports."""

from __future__ import annotations

import numpy as np
import pytest

import agents.detection as det
import fleet.analysis.separation as sep
from agents.detection import (
    Detection,
    intent_based,
    intent_based_own,
    state_based,
    state_based_own,
)
from agents.units import M_PER_FT, M_PER_NM

H, V, LOOK = 5 * M_PER_NM, 1000 * M_PER_FT, 300.0
KINDS = ("head-on", "crossing", "overtaking", "climbing")
FIELDS = ("t_in", "t_out", "t_cpa", "d_cpa")


def _rot(u: np.ndarray, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([c * u[0] - s * u[1], s * u[0] + c * u[1]])


def _encounter(
    rng: np.random.Generator, p: np.ndarray, v: np.ndarray, kind: str
) -> tuple[np.ndarray, np.ndarray]:
    """A neighbour of the aircraft at p with velocity v: near it (horizontal miss up to 1.5 h,
    vertical up to 1.5 v) at a time t_c of 20-400 s, some beyond the look-ahead."""
    u = v[:2] / np.hypot(v[0], v[1])
    speed, vz = rng.uniform(200, 250), 0.0
    if kind == "head-on":
        ang = np.pi + rng.normal(0, 0.05)
    elif kind == "crossing":
        ang = rng.choice([-1, 1]) * rng.uniform(np.pi / 3, 2 * np.pi / 3)
    elif kind == "overtaking":
        ang, speed = rng.normal(0, 0.03), np.hypot(v[0], v[1]) * rng.choice([0.6, 1.4])
    else:  # through the aircraft's level
        ang, vz = rng.uniform(-np.pi, np.pi), rng.choice([-1, 1]) * rng.uniform(5, 20)
    t_c = rng.uniform(20, 400)
    vo = np.array([*(speed * _rot(u, ang)), vz])
    miss = rng.uniform(0, 1.5 * H) * np.array([-u[1], u[0], 0.0])
    dz = 0.0 if kind == "climbing" else rng.choice([0.0, rng.uniform(-1.5 * V, 1.5 * V)])
    at_tc = p + v * t_c + miss + np.array([0.0, 0.0, dz])
    return at_tc - vo * t_c, vo


def _picture(seed: int, n_per_kind: int = 3) -> tuple[np.ndarray, np.ndarray, int, list[str]]:
    """Positions and velocities (N, 3) of a fleet: aircraft 0..k-1 and k+1.. are encounters of
    aircraft k (of every kind) and two far-away ones; k is in the middle of the order."""
    rng = np.random.default_rng(seed)
    psi = rng.uniform(0, 2 * np.pi)
    own_v = np.array([230 * np.cos(psi), 230 * np.sin(psi), rng.choice([0.0, -8.0, 8.0])])
    own_p = np.array([rng.uniform(-50e3, 50e3), rng.uniform(-50e3, 50e3), 9000.0])
    ps, vs, kinds = [], [], []
    for kind in KINDS:
        for _ in range(n_per_kind):
            p, v = _encounter(rng, own_p, own_v, kind)
            ps.append(p)
            vs.append(v)
            kinds.append(kind)
    for _ in range(2):  # never near
        ps.append(own_p + np.array([rng.uniform(300e3, 400e3), 0.0, 0.0]))
        vs.append(own_v.copy())
        kinds.append("far")
    k = len(ps) // 2
    ps.insert(k, own_p)
    vs.insert(k, own_v)
    return np.array(ps), np.array(vs), k, kinds


def _restricted(d: Detection, k: int) -> dict[int, tuple[float, ...]]:
    """The all-pairs detection's pairs holding aircraft k, keyed by the other's index in the
    picture [k, *others] (others: the fleet without k, in order)."""
    out = {}
    for q, (i, j) in enumerate(d.pairs.tolist()):
        if k in (i, j):
            other = j if i == k else i
            out[1 + (other if other < k else other - 1)] = tuple(
                float(getattr(d, f)[q]) for f in FIELDS
            )
    return out


def _own(d: Detection) -> dict[int, tuple[float, ...]]:
    assert (d.pairs[:, 0] == 0).all()
    return {
        int(j): tuple(float(getattr(d, f)[q]) for f in FIELDS) for q, j in enumerate(d.pairs[:, 1])
    }


def _assert_same(got: dict, want: dict) -> None:
    assert got.keys() == want.keys()
    for key, w in want.items():
        np.testing.assert_allclose(got[key], w, rtol=0, atol=1e-9)


@pytest.mark.parametrize("seed", range(8))
def test_state_based_own_equals_state_based_on_the_own_pairs(seed: int) -> None:
    p, v, k, kinds = _picture(seed)
    others = np.delete(np.arange(len(p)), k)
    want = _restricted(state_based(p, v, H, V, LOOK), k)
    got = _own(state_based_own(p[k], v[k], p[others], v[others], H, V, LOOK))
    _assert_same(got, want)
    assert len(want) >= 2  # the encounters give conflicts
    assert {kinds[j - 1] for j in want} <= set(KINDS)  # never the far ones


def test_the_random_encounters_cover_every_kind_with_conflicts() -> None:
    found = set()
    for seed in range(8):
        p, v, k, kinds = _picture(seed)
        others = np.delete(np.arange(len(p)), k)
        d = state_based_own(p[k], v[k], p[others], v[others], H, V, LOOK)
        found |= {kinds[j - 1] for j in d.pairs[:, 1].tolist()}
    assert found == set(KINDS)


def _intents(p: np.ndarray, v: np.ndarray, tau: np.ndarray, seed: int) -> np.ndarray:
    """(N, L, 3): each aircraft turning gently (a random turn rate) from its state."""
    rng = np.random.default_rng(seed)
    omega = rng.normal(0, 1e-3, len(p))[:, None]
    psi0 = np.arctan2(v[:, 1], v[:, 0])[:, None]
    speed = np.hypot(v[:, 0], v[:, 1])[:, None]
    psi = psi0 + omega * tau[None]
    dt = np.diff(tau, prepend=0.0)[None]
    step = np.stack([speed * np.cos(psi) * dt, speed * np.sin(psi) * dt, v[:, 2:3] * dt], -1)
    step[:, 0] = 0.0
    return p[:, None, :] + np.cumsum(step, axis=1)


@pytest.mark.parametrize("seed", range(8))
def test_intent_based_own_equals_intent_based_on_the_own_pairs(seed: int) -> None:
    p, v, k, _ = _picture(seed)
    tau = 2.0 * np.arange(161)  # past the look-ahead: those offsets are ignored
    intent = _intents(p, v, tau, seed)
    others = np.delete(np.arange(len(p)), k)
    want = _restricted(intent_based(intent, tau, H, V, LOOK), k)
    got = _own(intent_based_own(intent[k], intent[others], tau, H, V, LOOK))
    _assert_same(got, want)
    assert len(want) >= 2


def _head_on(offset_m: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Two aircraft 100 km apart at FL330, closing head-on at 2 x 200 m/s, the second offset
    laterally by offset_m."""
    own_p, own_v = np.array([0.0, 0.0, 10058.4]), np.array([200.0, 0.0, 0.0])
    oth_p, oth_v = np.array([[100e3, offset_m, 10058.4]]), np.array([[-200.0, 0.0, 0.0]])
    return own_p, own_v, oth_p, oth_v


def test_head_on_by_hand() -> None:
    assert H == 9260.0
    own_p, own_v, oth_p, oth_v = _head_on()
    d = state_based_own(own_p, own_v, oth_p, oth_v, H, V, LOOK)
    assert d.pairs.tolist() == [[0, 1]]
    assert d.t_in[0] == pytest.approx((100e3 - 9260) / 400, abs=1e-9)  # 226.85 s
    assert d.t_out[0] == pytest.approx((100e3 + 9260) / 400, abs=1e-9)  # 273.15 s
    assert d.t_cpa[0] == pytest.approx(250.0, abs=1e-9)
    assert d.d_cpa[0] == pytest.approx(0.0, abs=1e-9)
    both = state_based(np.vstack([own_p, oth_p]), np.vstack([own_v, oth_v]), H, V, LOOK)
    _assert_same(_own(d), _own(both))
    # 3 NM abeam: d_cpa 5556 m, in and out sqrt(h^2 - d^2) / 400 s either side of the CPA
    d = state_based_own(*_head_on(3 * M_PER_NM), H, V, LOOK)
    half = np.sqrt(9260.0**2 - 5556.0**2) / 400
    got = (d.t_in[0], d.t_out[0], d.t_cpa[0], d.d_cpa[0])
    np.testing.assert_allclose(got, (250 - half, 250 + half, 250.0, 5556.0), rtol=0, atol=1e-9)
    # the entry lies beyond a 200 s look-ahead: no conflict; 6 NM abeam never enters
    assert len(state_based_own(*_head_on(), H, V, 200.0).pairs) == 0
    assert len(state_based_own(*_head_on(6 * M_PER_NM), H, V, LOOK).pairs) == 0


def test_head_on_along_intents_by_hand() -> None:
    own_p, own_v, oth_p, oth_v = _head_on()
    tau = 2.0 * np.arange(151)
    own = own_p + tau[:, None] * own_v
    oth = oth_p[:, None, :] + tau[None, :, None] * oth_v[:, None, :]
    d = intent_based_own(own, oth, tau, H, V, LOOK)
    # the distance 100 km - 400 t is below 9260 m for 226.85 < t < 273.15: offsets 228..272
    assert d.pairs.tolist() == [[0, 1]]
    assert (d.t_in[0], d.t_out[0], d.t_cpa[0], d.d_cpa[0]) == (228.0, 272.0, 250.0, 0.0)


def test_climbing_through_the_level_by_hand() -> None:
    """3 NM abeam, the second 2000 ft below climbing at 1.25 m/s: within 1000 ft from
    1000 ft / 1.25 m/s = 243.84 s, inside the horizontal zone's 231.48-268.52 s: the entry is
    the vertical one, the exit the horizontal one."""
    own_p, own_v, oth_p, oth_v = _head_on(3 * M_PER_NM)
    oth_p = oth_p - [0.0, 0.0, 2000 * M_PER_FT]
    oth_v = oth_v + [0.0, 0.0, 1.25]
    d = state_based_own(own_p, own_v, oth_p, oth_v, H, V, LOOK)
    half = np.sqrt(9260.0**2 - 5556.0**2) / 400  # 18.52 s
    want = (1000 * M_PER_FT / 1.25, 250 + half, 250.0, 5556.0)
    got = (d.t_in[0], d.t_out[0], d.t_cpa[0], d.d_cpa[0])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    both = state_based(np.vstack([own_p, oth_p]), np.vstack([own_v, oth_v]), H, V, LOOK)
    _assert_same(_own(d), _own(both))


def test_an_empty_picture_detects_nothing() -> None:
    own_p, own_v, _, _ = _head_on()
    d = state_based_own(own_p, own_v, np.zeros((0, 3)), np.zeros((0, 3)), H, V, LOOK)
    assert d.pairs.shape == (0, 2) and len(d.t_in) == 0
    tau = 2.0 * np.arange(10)
    d = intent_based_own(np.zeros((10, 3)), np.zeros((0, 10, 3)), tau, H, V, LOOK)
    assert d.pairs.shape == (0, 2) and len(d.t_out) == 0


def test_the_analysis_re_exports_the_detection() -> None:
    for name in ("Detection", "LoSEvent", "intent_based", "los_events", "state_based"):
        assert getattr(sep, name) is getattr(det, name)
    assert set(sep.__all__) >= {"Detection", "LoSEvent", "intent_based", "los_events"}
    for name in sep.__all__:
        assert hasattr(sep, name)
