"""Hybrid model: domains, constrained dynamics, edges, relabeling, cycles (issue 3)."""

import numpy as np
import pytest

from quadhzd.hybrid import (
    Domain,
    Edge,
    GaitCycle,
    actuation_matrix,
    amble,
    apply_edge,
    bound,
    builtin_cycle,
    constrained_dynamics,
    control_affine,
    default_motors,
    dynamics_function,
    gallop,
    mirror_cycle,
    pace,
    pronk,
    trot,
    walk,
)
from quadhzd.model.robot import LEGS, load_robot

from fdcheck import assert_close_rel


@pytest.fixture(scope="module")
def robot():
    return load_robot("vision60")


def random_state(robot, rng):
    q = robot.q_nominal + rng.normal(0, 0.15, robot.nq)
    return q, rng.normal(0, 1.0, robot.nq)


ALL_DOMAINS = [d for c in (walk(), amble(), trot()) for d in c.domains] + [Domain("F", ()), Domain("S", LEGS)]


@pytest.mark.parametrize("domain", ALL_DOMAINS, ids=lambda d: f"{d.name}{''.join(d.stance)}")
def test_kkt_solution_satisfies_constrained_dynamics(robot, domain):
    rng = np.random.default_rng(0)
    legs = list(domain.stance)
    fun = dynamics_function(robot, domain)
    for _ in range(20):
        q, dq = random_state(robot, rng)
        u = rng.normal(0, 20, 12)
        qdd, lam = constrained_dynamics(robot, domain, q, dq, u)
        d, h = robot.mass_matrix(q), robot.bias(q, dq)
        j = robot.foot_jacobians(q, legs)
        bv = actuation_matrix(robot, domain)
        assert_close_rel(d @ qdd + h, bv @ u + j.T @ lam, 1e-9, "D qdd + H = B u + J^T lam")
        assert_close_rel(j @ qdd + robot.foot_drift(q, dq, legs), np.zeros(len(lam)), 1e-9, "J qdd + Jd dq = 0")
        qdd_c, lam_c = fun(q, dq, u)
        assert_close_rel(np.array(qdd_c).ravel(), qdd, 1e-9, "CasADi qdd")
        assert_close_rel(np.array(lam_c).ravel(), lam, 1e-9, "CasADi lam")
        f, g = control_affine(robot, domain, q, dq)
        assert_close_rel(f + g @ u, np.concatenate([dq, qdd]), 1e-9, "f + g u")


def test_default_actuation_follows_the_paper():
    assert default_motors(("FL", "RR")) == {("RR", "hip_pitch")}
    assert default_motors(("FL", "RL")) == {("RL", "hip_pitch")}
    assert default_motors(("FR", "RL", "RR")) == {("FR", "hip_pitch"), ("RL", "hip_pitch"), ("RR", "hip_roll")}
    assert default_motors(LEGS) == set()
    assert Domain("D", ("FL", "RR")).motor_mask().sum() == 11
    assert Domain("D", ("FL", "FR", "RR")).motor_mask().sum() == 9
    custom = Domain("D", ("FL", "RR"), motors=(True,) * 12)
    assert custom.motor_mask().all()


def test_relabel_is_an_involution_and_commutes_with_dynamics(robot):
    m = robot.mirror
    rng = np.random.default_rng(1)
    for _ in range(10):
        q, dq = random_state(robot, rng)
        x = np.concatenate([q, dq])
        np.testing.assert_array_equal(m.x(m.x(x)), x)
        u = rng.normal(0, 20, 12)
        for domain in ALL_DOMAINS:
            qdd, lam = constrained_dynamics(robot, domain, q, dq, u)
            qdd_m, lam_m = constrained_dynamics(robot, domain.mirrored(), m.q(q), m.q(dq), m.u(u))
            assert_close_rel(qdd_m, m.q(qdd), 1e-9, f"mirror {domain.name}")
        # feet and kinematics mirror too: foot i of R q is foot foot_perm[i] of q with y negated
        p, pm = robot.foot_positions(q), robot.foot_positions(m.q(q))
        assert_close_rel(pm, p[m.foot_perm] * [1, -1, 1], 1e-12, "feet")


def test_relabel_map_for_vision60_conventions(robot):
    m = robot.mirror
    names = robot.q_names
    pairs = {names[i]: (names[m.q_perm[i]], m.q_sign[i]) for i in range(robot.nq)}
    assert pairs["base_y"] == ("base_y", -1) and pairs["base_yaw"] == ("base_yaw", -1)
    assert pairs["base_roll"] == ("base_roll", -1) and pairs["base_pitch"] == ("base_pitch", 1)
    assert pairs["FL_hip_roll"] == ("FR_hip_roll", -1)
    assert pairs["RL_hip_pitch"] == ("RR_hip_pitch", 1) and pairs["FR_knee"] == ("FL_knee", 1)


@pytest.mark.parametrize("make", [walk, amble, trot, pace])
def test_builtin_cycles_validate(make):
    cycle = make()
    assert cycle.relabels
    last = cycle.edges[-1]
    assert last.relabel and cycle.physical_target(last).stance != cycle.domain(last.target).stance
    assert len(cycle.domains) == {"walk": 2, "amble": 2, "trot": 4, "pace": 1}[cycle.name]


def test_pace_and_bound_sequences():
    """The gaits the paper left to future work: pace (the lateral pairs exchange at once) and
    bound (front pair, rear pair; its relabeling keeps both pairs, so the mirror is a mirror
    image of the motion only)."""
    p, b = pace(), bound()
    assert [d.stance for d in p.domains] == [("FL", "RL")]
    assert p.physical_target(p.edges[0]).stance == ("FR", "RR")
    assert [d.stance for d in b.domains] == [("FL", "FR"), ("RL", "RR")]
    assert [e.kind for e in b.edges] == ["impact+liftoff", "impact+liftoff"]
    assert b.physical_target(b.edges[-1]).stance == ("FL", "FR") and b.relabels
    # two feet down: the paper's rule turns the right standing leg's hip pitch off
    assert not b.domains[0].motor_mask()[4] and not b.domains[1].motor_mask()[10]


def test_gallop_sequence():
    """Transverse gallop: single support RL, RR, FL, FR, then a flight domain with no stance feet;
    the relabeling makes the next stride RR, RL, FR, FL (the lead changes every stride)."""
    c = gallop()
    assert c.allow_flight and c.relabels
    assert [d.stance for d in c.domains] == [("RL",), ("RR",), ("FL",), ("FR",), ()]
    assert [e.kind for e in c.edges] == ["impact+liftoff"] * 3 + ["liftoff", "impact"]
    assert c.physical_target(c.edges[-1]).stance == ("RR",)
    # single support and flight: every motor on
    assert all(d.motor_mask().all() for d in c.domains)
    assert GaitCycle.from_dict(c.to_dict()) == c


def test_pronk_sequence():
    """Pronk: four feet, all lift into flight, all strike; six motors act in the stance (every
    hip roll off, and FR's and RR's hip pitch), as many as the four feet leave degrees of freedom."""
    c = pronk()
    assert c.allow_flight and c.relabels
    assert [d.stance for d in c.domains] == [LEGS, ()]
    assert [e.kind for e in c.edges] == ["liftoff", "impact"]
    mask = c.domains[0].motor_mask().reshape(4, 3)
    assert mask.sum() == 6 and not mask[:, 0].any() and not mask[1, 1] and not mask[3, 1]
    assert c.domains[1].motor_mask().all()
    assert GaitCycle.from_dict(c.to_dict()) == c


def test_trot_sequence():
    c = trot()
    assert [d.stance for d in c.domains] == [("FL", "RR"), ("FL", "FR", "RR"), ("FR", "RR"), ("FR", "RL", "RR")]
    assert [e.kind for e in c.edges] == ["impact", "liftoff", "impact", "liftoff"]


def test_broken_cycles_are_rejected_naming_the_domain():
    d1, d2, d3 = Domain("D1", ("FL", "RR")), Domain("D2", ("FL", "FR", "RR")), Domain("D3", ("FR", "RR"))
    with pytest.raises(ValueError, match="domain D2 has no outgoing edge"):
        GaitCycle("x", (d1, d2), (Edge("D1", "D2", strike=("FR",)),))
    with pytest.raises(ValueError, match="not one closed cycle"):
        GaitCycle("x", (d1, d2, Domain("D3", ("FL", "RR")), Domain("D4", ("FL", "FR", "RR"))),
                  (Edge("D1", "D2", strike=("FR",)), Edge("D2", "D1", lift=("FR",)),
                   Edge("D3", "D4", strike=("FR",)), Edge("D4", "D3", lift=("FR",))))
    with pytest.raises(ValueError, match="edge D1->D3 leaves feet"):
        GaitCycle("x", (d1, d3), (Edge("D1", "D3", strike=("FR",)), Edge("D3", "D1", lift=("FR",))))
    with pytest.raises(ValueError, match="names unknown domain D9"):
        GaitCycle("x", (d1,), (Edge("D1", "D9"),))


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match="unknown foot 'XX'"):
        Domain("D1", ("FL", "XX"))
    with pytest.raises(ValueError, match="domain F has no stance feet"):
        GaitCycle("x", (Domain("F", ()),), (Edge("F", "F", relabel=True),))
    with pytest.raises(ValueError, match="motors must have 12 entries"):
        Domain("D1", ("FL",), motors=(True,) * 3)
    with pytest.raises(ValueError, match="gait: unknown gait 'canter'"):
        builtin_cycle("canter")


def test_user_defined_pace_with_flight():
    pace = GaitCycle("pace", (Domain("D1", ("FL", "RL")), Domain("F1", ())),
                     (Edge("D1", "F1", lift=("FL", "RL")), Edge("F1", "D1", strike=("FR", "RR"), relabel=True)),
                     allow_flight=True)
    assert pace.physical_target(pace.edges[1]).stance == ("FR", "RR")


def test_impact_edge_resets_velocity(robot):
    cycle = trot()
    rng = np.random.default_rng(2)
    q, dq = random_state(robot, rng)
    edge = cycle.edges[0]
    x_plus, impulse = apply_edge(robot, cycle, edge, np.concatenate([q, dq]))
    legs = list(cycle.physical_target(edge).stance)
    j = robot.foot_jacobians(q, legs)
    assert np.abs(j @ x_plus[18:]).max() < 1e-10
    d = robot.mass_matrix(q)
    assert x_plus[18:] @ d @ x_plus[18:] <= dq @ d @ dq + 1e-9
    assert impulse.shape == (3 * len(legs),)
    np.testing.assert_array_equal(x_plus[:18], q)
    # lift-off is the identity; the relabeling edge applies R
    x_lift, _ = apply_edge(robot, cycle, cycle.edges[1], np.concatenate([q, dq]))
    np.testing.assert_array_equal(x_lift, np.concatenate([q, dq]))
    x_rel, _ = apply_edge(robot, cycle, cycle.edges[3], np.concatenate([q, dq]))
    np.testing.assert_array_equal(x_rel, robot.mirror.x(np.concatenate([q, dq])))


def test_mirror_cycle_maps_domains():
    c = mirror_cycle(trot())
    assert c.domains[0].stance == ("FR", "RL")
    assert c.edges[0].strike == ("FL",)


def test_one_mirror_map_in_every_form(robot):
    """The relabeling is one object (``robot.mirror``): its matrix, state, CasADi, motor-mask
    and stored forms all agree with ``Mirror.q``, and a gait file's copy is the same map."""
    import casadi as ca

    from quadhzd.model.mirror import Mirror

    m = robot.mirror
    rng = np.random.default_rng(3)
    q, dq = rng.normal(size=robot.nq), rng.normal(size=robot.nq)
    assert np.array_equal(m.matrix() @ q, m.q(q))
    assert np.array_equal(m.matrix(state=True) @ np.r_[q, dq], m.x(np.r_[q, dq]))
    assert np.allclose(np.asarray(ca.evalf(m.q(ca.DM(q)))).ravel(), m.q(q))
    sym = ca.MX.sym("q", robot.nq)
    assert np.allclose(np.asarray(ca.Function("f", [sym], [m.q(sym)])(q)).ravel(), m.q(q))
    assert np.array_equal(m.x(m.x(np.r_[q, dq])), np.r_[q, dq])  # an involution
    back = Mirror.from_dict(m.as_dict())
    assert np.array_equal(back.q(q), m.q(q)) and np.array_equal(back.u(q[6:]), m.u(q[6:]))
    mask = walk().domains[0].motor_mask()
    assert np.array_equal(m.motors(mask), walk().domains[0].mirrored().motor_mask())
    alpha = rng.normal(size=(2, robot.nu, 6))  # Bezier outputs: each coefficient column mirrors as u
    assert all(np.array_equal(m.outputs(alpha)[..., k], m.u(alpha[..., k])) for k in range(6))
