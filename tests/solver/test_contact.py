"""Two-particle analytics of the normal spring-dashpot (eq. 5, eq. 6)."""
import math

import numpy as np
import pytest

from solver.config import Material, Numerics, contact_time
from solver.kernels import BoxControl, Kernel, contact_sums
from solver.state import B_LXDOT, State


def pair_state(r1, r2, m, gap, v_rel, L=0.2, x_mid=0.1):
    """Two disks on the x axis, ``gap`` apart, approaching at ``v_rel``."""
    m1, m2 = m.rho * math.pi * r1**2, m.rho * math.pi * r2**2
    pos = [[x_mid - r1 - gap / 2, x_mid], [x_mid + r2 + gap / 2, x_mid]]
    # zero total momentum
    v1 = v_rel * m2 / (m1 + m2)
    v2 = -v_rel * m1 / (m1 + m2)
    return State.new(pos, [r1, r2], [m1, m2], L, L, velocities=[[v1, 0], [v2, 0]]), m1, m2


@pytest.mark.parametrize("radii", [(3.7e-3, 3.7e-3), (3.7e-3, 7.4e-3), (5.0e-3, 6.5e-3)],
                         ids=["equal-smallest", "unequal-extremes", "unequal-mid"])
def test_restitution_and_contact_duration(radii):
    """e = exp(-eta t_c) within 1 % and t_c within one step, at the default
    dt, for contact phases spread over one time step."""
    m = Material(gamma_b=0.0)
    r1, r2 = radii
    v0 = 0.1
    dt = Numerics().time_step(m)
    m1, m2 = m.rho * math.pi * r1**2, m.rho * math.pi * r2**2
    m_r = m1 * m2 / (m1 + m2)
    eta = m.gamma_p / (2 * m_r)
    omega = math.sqrt(m.k / m_r - eta**2)
    t_c = math.pi / omega
    e_theory = math.exp(-eta * t_c)
    for phase in np.linspace(0.0, 1.0, 7, endpoint=False):
        st, _, _ = pair_state(r1, r2, m, v0 * dt * (20 + phase), v0)
        kern = Kernel(st, m, Numerics())
        ctrl = BoxControl()
        in_contact = 0
        for _ in range(int(3 * t_c / dt) + 40):
            kern.advance(1, ctrl)
            in_contact += contact_sums(st, m, with_contacts=False).n_contacts
        v = st.by_id(st.vel)
        e = -(v[0, 0] - v[1, 0]) / v0
        assert abs(e / e_theory - 1) < 0.01, (phase, e, e_theory)
        assert abs(in_contact * dt - t_c) <= dt, (in_contact, t_c / dt)


def test_default_dt_is_t_c_over_50_and_e_is_0_8():
    """The paper's numbers: dt ~ 1.3e-5 s and e = 0.8 for the smallest pair."""
    m = Material()
    t_c = contact_time(m)
    assert Numerics().time_step(m) == pytest.approx(t_c / 50)
    assert Numerics().time_step(m) == pytest.approx(1.306e-5, rel=1e-3)
    m_r = m.m_min / 2
    assert math.exp(-m.gamma_p / (2 * m_r) * t_c) == pytest.approx(0.8, abs=1e-3)


def test_force_law_matches_lammps_pairtest():
    """tests/benchmarks/lammps/pairtest.in: delta = 1e-4 m, approach 0.2 m/s
    gives |F| = k delta + gamma_p ddelta/dt = 1.05876 N."""
    m = Material(rho=20.0, r_min=0.005, r_max=0.005, gamma_b=0.0)
    st = State.new([[0.05, 0.05], [0.0599, 0.05]], [0.005, 0.005], [1.0, 1.0], 0.1, 0.1,
                   velocities=[[0.1, 0.3], [-0.1, 0.0]])
    Kernel(st, m, Numerics()).build()
    cs = contact_sums(st, m)
    assert cs.n_contacts == 1
    assert cs.contact_data[0, 3] == pytest.approx(1.0587600000, rel=1e-12)


def test_dashpot_sees_affine_velocity_across_periodic_boundary():
    """A pair straddling the x boundary feels the box motion exactly as the
    same pair in the interior: d(delta)/dt includes D l across images."""
    m = Material(gamma_b=0.0)
    r = 5e-3
    L = 0.2
    forces = []
    for x1 in (0.1, L - 0.004):   # interior, then across the boundary
        x2 = (x1 + 2 * r - 1e-4) % L
        st = State.new([[x1, 0.1], [x2, 0.1]], [r, r], [1.0, 1.0], L, L)
        st.box[B_LXDOT] = -0.5 * L  # compression rate D = -0.5 /s
        Kernel(st, m, Numerics()).build()
        cs = contact_sums(st, m)
        assert cs.n_contacts == 1
        forces.append(cs.contact_data[0, 3])
    D = -0.5
    expected = m.k * 1e-4 - m.gamma_p * D * (2 * r - 1e-4)
    assert forces[0] == pytest.approx(expected, rel=1e-9)
    assert forces[1] == pytest.approx(expected, rel=1e-9)


def test_clip_attractive_force():
    """With clipping on, a fast-separating contact carries no pull."""
    m = Material(gamma_b=0.0, clip_attractive=True)
    r = 5e-3
    st = State.new([[0.1, 0.1], [0.1 + 2 * r - 1e-6, 0.1]], [r, r], [1.0, 1.0], 0.2, 0.2,
                   velocities=[[-1.0, 0], [1.0, 0]])
    Kernel(st, m, Numerics()).build()
    assert contact_sums(st, m).contact_data[0, 3] == 0.0
    m2 = Material(gamma_b=0.0)
    assert contact_sums(st, m2).contact_data[0, 3] < 0.0
