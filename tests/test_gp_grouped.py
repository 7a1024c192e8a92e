"""ExactGP grouped by command (slot order) with an unfolded buffer: against dense solves and
volume differences (independent of the factored products), bit-exact resume, lazy B."""

import numpy as np
import pytest

from soarbench.gp import ExactGP, SquaredExponential
from tests import _gp_oracle as ref

LS = np.array([30.0, 0.5, 4.0, 1.5, 1.2])
SF2, SN2 = 5.0, 0.2
LO = np.array([0.0, -np.pi, 10.0, -1.0, -1.0])
HI = np.array([200.0, np.pi, 35.0, 1.0, 1.0])
PERIODS = [None, 2 * np.pi, None, None, None]
CMDS = np.array([(r, p) for r in (-1.0, 0.0, 1.0) for p in (-1.0, 0.0, 1.0)])


def kernel():
    return SquaredExponential(LS, SF2, PERIODS)


def draw(rng, n):
    x = LO + (HI - LO) * rng.random((n, 5))
    x[:, 3:] = CMDS[rng.integers(0, 9, n)]
    return x


def lookahead_batch(rng, n_states):
    """n_states states x 9 actions, state-major, in sets as the look-ahead sends them."""
    states = draw(rng, n_states)[:, :3]
    Xs = np.column_stack([np.repeat(states, 9, axis=0), np.tile(CMDS, (n_states, 1))])
    return Xs


def volume_gain(X, y, S):
    """V(X) - V(X u S) from two fresh ungrouped GPs (variance_volume: W afresh, tr(K^-1 W))."""
    a = ExactGP.fit(kernel(), SN2, LO, HI, X, y)
    b = ExactGP.fit(kernel(), SN2, LO, HI, np.vstack([X, S]), np.zeros(len(X) + len(S)))
    return a.variance_volume() - b.variance_volume()


def grown(rng, n=120, flush_every=7, removals=(5, 40)):
    gp = ExactGP(kernel(), SN2, LO, HI, flush_every=flush_every, group_dims=(3, 4))
    X = draw(rng, n)
    gp.information_gain(X[:1])  # B from the first query on, as a look-ahead learner
    for i, x in enumerate(X):
        gp.learn(x, rng.standard_normal(), 0.3 * rng.standard_normal(gp.n + 1))
        if i in removals:
            gp.remove(i // 2)
    return gp


def test_grouped_gp_matches_dense_solves_with_the_buffer_pending():
    rng = np.random.default_rng(0)
    gp = grown(rng)
    assert gp._m > 0  # the last adds are still in the buffer
    assert sorted(np.asarray(gp._slot[: gp.n]).tolist()) == list(range(gp.n))
    Xs = draw(rng, 60)
    mean, var = gp.predict(Xs)
    m_ref, v_ref, a_ref = ref.posterior(gp.X, gp.y, Xs, LS, SF2, SN2, {1})
    np.testing.assert_allclose(mean, m_ref, rtol=1e-9, atol=1e-9 * np.abs(m_ref).max())
    np.testing.assert_allclose(var, v_ref, rtol=1e-9, atol=1e-9 * SF2)
    np.testing.assert_allclose(gp.alpha, a_ref, rtol=1e-9, atol=1e-9 * np.abs(a_ref).max())
    errs = gp.check()  # B against K^-1 W K^-1 from scratch
    assert max(errs.values()) < 1e-9, errs


def test_lookahead_gains_with_the_buffer_pending_equal_volume_differences():
    rng = np.random.default_rng(1)
    gp = grown(rng)
    assert gp._m > 0
    Xs = lookahead_batch(rng, 4)
    ids = np.repeat(np.arange(4), 9)  # one set per state: 9 actions
    ids[:9] = np.arange(9) % 3  # and three sets mixing the first state's actions
    joint = gp.joint_information_gain(Xs, ids, 4)
    for s in range(4):
        assert joint[s] == pytest.approx(volume_gain(gp.X, gp.y, Xs[ids == s]), rel=1e-8)
    single = gp.information_gain(Xs)
    for j in (0, 13, 35):
        assert single[j] == pytest.approx(volume_gain(gp.X, gp.y, Xs[j:j + 1]), rel=1e-8)


def test_buffer_corrections_equal_the_folded_gp():
    """Gains on the unfolded buffer (factored and plain paths) against the same GP folded."""
    rng = np.random.default_rng(2)
    gp = grown(rng, n=150, flush_every=64, removals=())
    assert gp._m > 20
    folded = ExactGP.from_state_dict(gp.state_dict())
    folded.flush()
    Xs = lookahead_batch(rng, 11)
    ids = np.concatenate([np.arange(9), 9 + np.repeat(np.arange(2), 45)])
    np.testing.assert_allclose(gp.joint_information_gain(Xs, ids, 11),
                               folded.joint_information_gain(Xs, ids, 11), rtol=1e-11)
    np.testing.assert_allclose(gp.information_gain(Xs), folded.information_gain(Xs),
                               rtol=1e-10)
    Xr = draw(rng, 12)
    Xr[:, 3:] = rng.uniform(-1, 1, (12, 2))  # no product structure: the plain path
    np.testing.assert_allclose(gp.information_gain(Xr), folded.information_gain(Xr),
                               rtol=1e-10)
    assert gp._m > 20  # queries do not fold


def test_grouped_state_dict_round_trip_continues_bit_for_bit():
    rng = np.random.default_rng(3)
    gp = grown(rng, n=60, flush_every=9)
    assert gp._m > 0
    state = gp.state_dict()
    assert "W" not in state  # W is never stored
    twin = ExactGP.from_state_dict(state)
    for key, arr in twin.state_dict().items():
        assert np.array_equal(arr, state[key], equal_nan=arr.dtype.kind == "f"), key
    Xs = lookahead_batch(rng, 3)
    ids = np.repeat(np.arange(3), 9)
    steps = [(draw(rng, 1)[0], rng.standard_normal()) for _ in range(12)]
    for g in (gp, twin):
        for x, y in steps:
            g.learn(x, y, np.full(g.n + 1, 0.1))
    assert np.array_equal(gp.alpha, twin.alpha)
    assert np.array_equal(gp.joint_information_gain(Xs, ids, 3),
                          twin.joint_information_gain(Xs, ids, 3))


def test_b_is_kept_only_after_the_first_information_query():
    rng = np.random.default_rng(4)
    X = draw(rng, 40)
    y = rng.standard_normal(40)
    gp = ExactGP(kernel(), SN2, LO, HI, flush_every=8)
    for x, t in zip(X, y, strict=True):
        gp.add(x, t)
    assert not gp.tracks_information and "B" not in gp.state_dict()
    assert set(gp.check()) == {"Ki", "alpha"}
    S = lookahead_batch(rng, 1)
    gains = gp.information_gain(S)  # B built here from scratch, then kept
    assert gp.tracks_information and "B" in gp.state_dict()
    for j in (0, 4, 8):
        assert gains[j] == pytest.approx(volume_gain(X, y, S[j:j + 1]), rel=1e-8)
    for x in draw(rng, 10):
        gp.add(x, 0.0)
    assert max(gp.check().values()) < 1e-9


def test_group_by_only_before_the_first_point():
    gp = ExactGP(kernel(), SN2, LO, HI)
    gp.add(LO, 1.0)
    with pytest.raises(ValueError, match="before the first point"):
        gp.group_by((3, 4))
    with pytest.raises(ValueError, match="group_dims"):
        ExactGP(kernel(), SN2, LO, HI, group_dims=(0, 1, 2, 3, 4))


def test_lookahead_level_sets_of_81_equal_volume_differences():
    """Sets as the look-ahead's deepest level sends them (9 states x 9 actions each: the
    whole-set assembly and the Cholesky trace) against volume differences of fresh GPs."""
    rng = np.random.default_rng(3)
    gp = grown(rng)
    Xs = lookahead_batch(rng, 1 + 9 + 18)
    # level 0: the root's 9 actions alone; level 1: each state's 9 actions; level 2: 81 each
    ids = np.concatenate([np.arange(9), 9 + np.repeat(np.arange(9), 9),
                          18 + np.repeat(np.arange(2), 81)])
    joint = gp.joint_information_gain(Xs, ids, 20)
    for s in (0, 9, 18, 19):
        assert joint[s] == pytest.approx(volume_gain(gp.X, gp.y, Xs[ids == s]), rel=1e-8)


def test_no_workspace_buffer_holds_uninitialised_memory(monkeypatch):
    """Every array numpy hands out empty is filled with inf (as garbage memory may be): after a
    look-ahead's gains every workspace buffer holds finite numbers only, and the gains are the
    same. The B products a decision skips by symmetry are still read by the pair terms' GEMMs
    (the entries they give are replaced by their mirrors), so the workspace must zero its
    buffers: garbage there once warned "invalid value encountered in matmul"."""
    rng = np.random.default_rng(3)
    gp = grown(rng, n=150, flush_every=64, removals=())
    Xs = lookahead_batch(rng, 11)
    ids = np.concatenate([np.arange(9), 9 + np.repeat(np.arange(2), 45)])
    want = gp.joint_information_gain(Xs, ids, 11)
    fresh = ExactGP.from_state_dict(gp.state_dict())  # its own, new workspace
    real = np.empty

    def inf_empty(*args, **kwargs):
        a = real(*args, **kwargs)
        if a.dtype.kind == "f":
            a.fill(np.inf)
        return a

    monkeypatch.setattr(np, "empty", inf_empty)
    got = fresh.joint_information_gain(Xs, ids, 11)
    monkeypatch.undo()
    np.testing.assert_array_equal(got, want)
    buffers = fresh._workspace._flat
    assert "products" in buffers
    for name, buf in buffers.items():
        assert np.isfinite(buf).all(), name
