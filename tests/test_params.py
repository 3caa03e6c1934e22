"""RobotParams: the paper's values, derived quantities by hand, validation, pytree behaviour.

Expected values are worked out here from the paper's formulas (3.7)-(3.11),
(3.47) with plain Python floats, never by calling the properties under test.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mecjax
from mecjax.params import FIELDS, RobotParams, check_for_model

# Section 4 of the paper (g is ours: the paper does not print it).
PAPER = dict(
    R=0.035, r=0.015, s_x=0.095, s_y=0.158, m_p=2.0, m_k=0.4,
    I_k=0.0005, I_pzp=0.0178, I_kzp=0.0139, f=0.002, g=9.81,
)
POSITIVE = ("R", "s_x", "s_y", "m_p", "m_k", "I_pzp")
NON_NEGATIVE = tuple(n for n in FIELDS if n not in POSITIVE)


def test_paper_values():
    p = RobotParams.paper()
    assert FIELDS == tuple(PAPER)
    for name, value in PAPER.items():
        assert float(getattr(p, name)) == value, name


def test_derived_quantities_by_hand():
    p = RobotParams.paper()
    # (3.7): 2 + 4 * 0.4
    assert float(p.m_pc) == pytest.approx(3.6, rel=1e-15)
    # (3.8): 0.0178 + 4 * 0.0139
    assert float(p.I_pc) == pytest.approx(0.0734, rel=1e-14)
    assert float(p.rho) == pytest.approx(0.05, rel=1e-15)
    assert float(p.L) == pytest.approx(0.253, rel=1e-15)
    # (3.9): 3.6 * 0.05^2 / 8
    assert float(p.A) == pytest.approx(0.001125, rel=1e-14)
    # (3.10): 0.0734 * 0.0025 / (16 * 0.253^2) = 0.0001835 / 1.024144
    assert float(p.B) == pytest.approx(0.0001835 / 1.024144, rel=1e-13)
    assert float(p.B) == pytest.approx(1.791740e-4, rel=1e-6)
    # (3.11)
    assert float(p.C) == 0.0005
    # (3.47): N = G_r / 4 = 3.6 * 9.81 / 4
    assert float(p.G_r) == pytest.approx(35.316, rel=1e-14)
    assert float(p.N) == pytest.approx(8.829, rel=1e-14)


def test_derived_quantities_follow_overrides():
    p = RobotParams.paper(m_p=3.0, m_k=0.5, R=0.04, r=0.01, s_x=0.1, s_y=0.2, I_pzp=0.02, I_kzp=0.01, g=10.0)
    m_pc = 3.0 + 4 * 0.5
    I_pc = 0.02 + 4 * 0.01
    assert float(p.A) == pytest.approx(m_pc * 0.05**2 / 8, rel=1e-14)
    assert float(p.B) == pytest.approx(I_pc * 0.05**2 / (16 * 0.3**2), rel=1e-14)
    assert float(p.N) == pytest.approx(m_pc * 10.0 / 4, rel=1e-14)


def test_paper_rejects_unknown_field():
    with pytest.raises(TypeError, match="bogus"):
        RobotParams.paper(bogus=1.0)


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_raises_naming_field(name, bad):
    with pytest.raises(ValueError, match=rf"RobotParams\.{name}\b.*finite"):
        RobotParams.paper(**{name: bad})


@pytest.mark.parametrize("name", FIELDS)
def test_negative_raises_naming_field(name):
    with pytest.raises(ValueError, match=rf"RobotParams\.{name}\b.*non-negative"):
        RobotParams.paper(**{name: -0.001})


@pytest.mark.parametrize("name", POSITIVE)
def test_zero_raises_where_positive_needed(name):
    with pytest.raises(ValueError, match=rf"RobotParams\.{name}\b.*positive"):
        RobotParams.paper(**{name: 0.0})


@pytest.mark.parametrize("name", ["f", "I_k"])
def test_zero_valid(name):
    p = RobotParams.paper(**{name: 0.0})
    assert float(getattr(p, name)) == 0.0


def test_batched_field_error_names_robot_index():
    with pytest.raises(ValueError, match=r"RobotParams\.m_p\b.*robot 1 of the batch"):
        RobotParams.paper(m_p=np.array([2.0, -1.0, 3.0]))
    with pytest.raises(ValueError, match=r"RobotParams\.s_y\b.*robot 2 of the batch"):
        RobotParams.paper(s_y=np.array([0.1, 0.2, np.nan]))
    with pytest.raises(ValueError, match=r"RobotParams\.R\b.*positive.*robot 0 of the batch"):
        RobotParams.paper(R=np.array([0.0, 0.03]))


def test_replace_validates():
    p = RobotParams.paper()
    with pytest.raises(ValueError, match=r"RobotParams\.m_k"):
        p.replace(m_k=-1.0)
    assert float(p.replace(m_k=0.5).m_k) == 0.5


def test_I_k_zero_valid_for_rigid_rejected_for_paper():
    p = RobotParams.paper(I_k=0.0)
    check_for_model(p, "rigid")  # no error
    with pytest.raises(ValueError, match=r"I_k.*paper"):
        check_for_model(p, "paper")
    with pytest.raises(ValueError, match=r"I_k.*robot 1 of the batch"):
        check_for_model(RobotParams.paper(I_k=np.array([5e-4, 0.0])), "paper")
    with pytest.raises(ValueError, match="model"):
        check_for_model(RobotParams.paper(), "bogus")


def test_I_k_zero_in_rollout():
    p = RobotParams.paper(I_k=0.0)
    state0 = mecjax.State.from_body(p, jnp.zeros(3), jnp.array([0.3, 0.1, 0.2]))
    tau = jnp.full((50, 4), 0.01)  # the shape other tests use: one compilation for all
    with pytest.raises(ValueError, match=r"I_k"):
        mecjax.rollout(p, state0, tau, 0.01, model="paper")
    traj = mecjax.rollout(p, state0, tau, 0.01, model="rigid")
    assert np.all(np.isfinite(np.asarray(traj.pose)))
    assert np.all(np.isfinite(np.asarray(traj.phi_dot)))


def test_pytree_round_trip():
    p = RobotParams.paper()
    leaves, treedef = jax.tree_util.tree_flatten(p)
    # The paper's eleven fields, then the lateral gain (1.0: the paper's ideal wheel).
    assert leaves == [PAPER[n] for n in FIELDS] + [1.0]
    q = jax.tree_util.tree_unflatten(treedef, leaves)
    assert isinstance(q, RobotParams)
    assert q.to_dict() == p.to_dict()
    doubled = jax.tree_util.tree_map(lambda x: 2 * x, p)
    assert float(doubled.m_p) == 4.0 and float(doubled.I_k) == 0.001
    # Through jit: the pytree is rebuilt from tracers without validation errors.
    out = jax.jit(lambda q: q.A + q.B)(p)
    assert float(out) == pytest.approx(0.001125 + 0.0001835 / 1.024144, rel=1e-13)


def test_batch_with_vmap_equals_loop():
    robots = [RobotParams.paper(m_p=m, s_x=s) for m, s in [(2.0, 0.095), (3.0, 0.12), (1.5, 0.08)]]
    batch = jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *robots)
    assert batch.m_p.shape == (3,)
    derived = jax.vmap(lambda q: jnp.stack([q.m_pc, q.I_pc, q.A, q.B, q.C, q.N]))(batch)
    for i, q in enumerate(robots):
        m_pc = q.m_p + 4 * q.m_k
        I_pc = q.I_pzp + 4 * q.I_kzp
        rho, L = q.R + q.r, q.s_x + q.s_y
        expected = [m_pc, I_pc, m_pc * rho**2 / 8, I_pc * rho**2 / (16 * L**2), q.I_k, m_pc * q.g / 4]
        np.testing.assert_allclose(np.asarray(derived[i]), expected, rtol=1e-13)
    # A concrete batch is validated on construction too.
    RobotParams(**{n: np.asarray(getattr(batch, n)) for n in FIELDS})


def test_astype_float32():
    p = RobotParams.paper().astype(jnp.float32)
    for name in FIELDS:
        leaf = getattr(p, name)
        assert leaf.dtype == jnp.float32, name
        assert float(leaf) == pytest.approx(PAPER[name], rel=1e-6)
    assert p.A.dtype == jnp.float32 and p.N.dtype == jnp.float32
    assert float(p.A) == pytest.approx(0.001125, rel=1e-6)
    assert p.astype(jnp.float64).m_p.dtype == jnp.float64


@pytest.mark.parametrize("value", ["0.4", 0.4 + 0.1j, None, True])
def test_a_field_that_is_no_real_number_is_a_type_error_naming_it(value):
    with pytest.raises(TypeError, match=r"RobotParams\.m_k must be a real number"):
        mecjax.RobotParams.paper(m_k=value)


def test_check_for_model_wants_robot_params():
    from mecjax.params import check_for_model

    with pytest.raises(TypeError, match=r"params must be a mecjax\.RobotParams, got dict: build one with RobotParams\.paper\(\)"):
        check_for_model(mecjax.RobotParams.paper().to_dict(), "rigid")
