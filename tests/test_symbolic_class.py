"""The class boundary of a user's system (docs/normal_form.md, "Which systems reach the
chain"): each condition refused with a ConfigError naming it and the term that breaks it,
each with a system just inside it; every system accepted here, and the built-in plants
entered as Lagrangians, balanced from 0.1 rad by the finite-time controller of the README's
recipe."""

import numpy as np
import pytest
import sympy as sp

import underact as ua
from tests.test_symbolic import cart_system, rotary_system, wheel_system
from underact.errors import ConfigError
from underact.symbolic import system_from_lagrangian, system_from_matrices

qa, qu, qad, qud = sp.symbols("q_a q_u q_a_dot q_u_dot")
I1, I2, m2, L1, l2, c1, k, b, g = sp.symbols("I1 I2 m2 L1 l2 c1 k b g", positive=True)
VALUES = {I1: 0.01, I2: 0.005, m2: 0.1, L1: 0.2, l2: 0.1, c1: 0.05, k: 0.05, b: 1e-3, g: 9.81}
# a two-link arm in a vertical plane, shoulder actuated (q_a, absolute), elbow free (q_u,
# relative): M depends on q_u only
M_ARM = sp.Matrix([[I1 + I2 + m2 * L1**2 + 2 * m2 * L1 * l2 * sp.cos(qu),
                    I2 + m2 * L1 * l2 * sp.cos(qu)],
                   [I2 + m2 * L1 * l2 * sp.cos(qu), I2]])
V_LINK2 = m2 * l2 * g * sp.cos(qu)


def arm(V, name, M=M_ARM):
    v = sp.Matrix([qad, qud])
    T = (v.T * M * v)[0] / 2
    used = (T.free_symbols | sp.sympify(V).free_symbols) - {qa, qu, qad, qud}
    return system_from_lagrangian(T, V, [qa, qu], [qad, qud], actuated=qa, name=name,
                                  params={s: VALUES[s] for s in used})


def coriolis_and_gravity(V):
    """h of the arm from its Lagrangian (for system_from_matrices)."""
    v = sp.Matrix([qad, qud])
    Mv = M_ARM * v
    T = (v.T * M_ARM * v)[0] / 2
    return (Mv.jacobian([qa, qu]) * v - sp.Matrix([sp.diff(T, s) for s in (qa, qu)])
            + sp.Matrix([sp.diff(V, s) for s in (qa, qu)]))


def matrices(h, name, V=V_LINK2, M=M_ARM):
    used = (M.free_symbols | sp.Matrix(h).free_symbols | sp.sympify(V).free_symbols) - {
        qa, qu, qad, qud}
    return system_from_matrices(M, h, V, [qa, qu], [qad, qud], actuated=qa, name=name,
                                params={s: VALUES[s] for s in used})


# --- refused: one system per condition, the message names the condition and the term --------
REFUSED = {
    # (P) gravity on both links, coupled: dV/dq_u depends on q_a (the pendubot's potential)
    "potential coupling": (
        lambda: arm(c1 * g * sp.cos(qa) + m2 * l2 * g * sp.cos(qa + qu), "pendubot"),
        r"V: the potential couples the coordinates: dV/dq_u has the term "
        r"-g\*l2\*m2\*sin\(q_a \+ q_u\)"),
    # (P) the same through h given directly: the unactuated row depends on q_a
    "unactuated row on q_a": (
        lambda: matrices(coriolis_and_gravity(V_LINK2) + sp.Matrix([0, k * qa]), "spring-qa"),
        r"h: the unactuated row depends on the actuated coordinate q_a \(the term k\*q_a\)"),
    # (E) upright is not an equilibrium of the unactuated coordinate: a tilted potential
    "equilibrium, unactuated": (
        lambda: arm(V_LINK2 + k * qu, "tilted"),
        r"V: the unactuated \(q_u\) row of h is k at upright at rest"),
    # (E) ... nor of the actuated one with u = 0: a constant torque on q_a
    "equilibrium, actuated": (
        lambda: arm(V_LINK2 + k * qa, "pushed"),
        r"V: the actuated \(q_a\) row of h is k at upright at rest"),
    # inertia depending on the actuated coordinate (the acrobot's case)
    "inertia on q_a": (
        lambda: arm(V_LINK2, "acrobot-like", M=M_ARM.subs(qu, qa)),
        r"M: depends on the actuated coordinate q_a"),
    # the input on the unactuated coordinate too
    "input": (
        lambda: system_from_lagrangian(qad**2 + qud**2 + sp.cos(qu) * qad * qud, V_LINK2,
                                       [qa, qu], [qad, qud], actuated=qa,
                                       input_vector=[1, sp.sin(qu)],
                                       params={m2: 0.1, l2: 0.1, g: 9.81}),
        r"input_vector: the input must act on the actuated coordinate only"),
    # (C) a constant M without inertia coupling: the input never reaches q_u
    "no coupling, constant M": (
        lambda: system_from_lagrangian(qad**2 / 2 + qud**2 / 2, V_LINK2, [qa, qu], [qad, qud],
                                       actuated=qa, params={m2: 0.1, l2: 0.1, g: 9.81}),
        r"M: m_au = 0: with a constant M and no inertia coupling"),
    # the flat output's chain is exact only without damping on q_u
    "damped flat output": (
        lambda: matrices([0, -m2 * l2 * g * sp.sin(qu) + b * qud], "damped-wheel",
                         M=sp.Matrix([[I2, I2], [I2, I1 + I2]])),
        r"h: with a constant M the unactuated row of h must be dV/dq_u alone"),
    # gravity must act on the chain at upright: d z2'/d z3 = 0 for a quartic potential
    "gravity at upright": (
        lambda: arm(-m2 * g * qu**4, "flat-top"),
        r"V: d z2'/d z3 = 0 at the origin: gravity does not act on the chain at upright "
        r"\(d h_u/dq_u = 0 at rest, d\^2V/dq_u\^2 = 0"),
    # (C) the coupling m_au vanishing at upright (no z1 there)
    "coupling at upright": (
        lambda: arm(V_LINK2, "uncoupled", M=sp.Matrix([[I1 + I2, I2 * sp.sin(qu)],
                                                       [I2 * sp.sin(qu), I2]]))
        .plant().normal_form(),
        r"m_au = 0.0 at upright"),
    # the input gain phi_n vanishing inside the domain
    "input gain": (
        lambda: system_from_lagrangian(
            (sp.Matrix([qad, qud]).T * M_ARM * sp.Matrix([qad, qud]))[0] / 2, V_LINK2,
            [qa, qu], [qad, qud], actuated=qa, input_vector=[sp.cos(2 * qu), 0],
            params={s: VALUES[s] for s in (I1, I2, m2, L1, l2, g)}).plant().normal_form(),
        r"the input gain phi_n = d z4'/du vanishes or changes sign on the domain"),
}


@pytest.mark.parametrize("condition", list(REFUSED))
def test_a_system_outside_the_class_is_refused_naming_the_condition(condition):
    build, message = REFUSED[condition]
    with pytest.raises(ConfigError, match=message):
        build()


# --- accepted: just inside each condition; each balanced by the README's recipe --------------
ACCEPTED = {
    # gravity on both links, separable: V = V_a(q_a) + V_u(q_u)
    "separable potential": lambda: arm(c1 * g * sp.cos(qa) + V_LINK2, "two-gravities"),
    # a spring on the actuated joint: V_a(q_a) with dV_a/dq_a = 0 at upright
    "spring on q_a": lambda: arm(k * qa**2 / 2 + V_LINK2, "arm-spring"),
    "arm": lambda: arm(V_LINK2, "arm"),
    # h given directly, with viscous damping on the unactuated joint (velocity terms allowed)
    "damped, from matrices": lambda: matrices(
        coriolis_and_gravity(V_LINK2) + sp.Matrix([0, b * qud]), "damped-arm"),
    "rotary pendulum": lambda: rotary_system()[0],
    "cart-pole": lambda: cart_system()[0],
    "inertia wheel": lambda: wheel_system()[0],
}


def readme_recipe(system):
    """The design of the README's example: the cart-pole's poles, the chain scaled to unit
    gain, adapting a where m_uu/m_au = a / cos(q_u)."""
    design = ua.FiniteTimeDesign(
        name="tuned", beta=tuple(ua.gains_from_poles([-1.3 * 2.75**i for i in range(4)])),
        gamma=1e-3, rbf=ua.RBFNetwork.grid(4, input_scale=(1.0, 5.0, 1.0, 10.0)),
        a_estimator=50.0 if system.a_over_cos else 0.0)
    return ua.FiniteTimeController(design, system.params())


@pytest.mark.parametrize("which", list(ACCEPTED))
def test_every_accepted_system_is_balanced_from_a_tenth_of_a_radian(which):
    system = ACCEPTED[which]()
    row = ua.simulate([system.params()], readme_recipe(system), np.array([0.0, 0.0, 0.1, 0.0]),
                      t_final=8.0, stop_on_settle=True, lanes=1).row(0)
    assert not row["diverged"], row["divergence_reason"]
    assert row["settled"], which
