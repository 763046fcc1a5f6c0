"""The kernel contract (status bits, box, counter, control and sum slots, the
typed argument classes) is declared once in solver/_core.pxd; Python reads it
from there.  These tests check that both sides agree in what they do, not
just in numbers, and that an argument cannot be misplaced silently."""
import numpy as np
import pytest

from solver import _core
from solver.errors import SimulationError, raise_for_status
from solver.config import Material
from solver.kernels import BoxControl, Kernel, contact_law, contact_sums
from solver.measure import measure, stress_tensor
from solver.state import B_LX, B_LY, B_NSIZE, B_SXX, B_SYY, I_NSIZE, I_STEP, State


def test_status_bits_are_distinct_powers_of_two():
    bits = [_core.STATUS_NONFINITE, _core.STATUS_OVERLAP, _core.STATUS_LIST_OVERFLOW, _core.STATUS_BOX_TOO_SMALL]
    assert _core.STATUS_OK == 0
    assert all(b > 0 and b & (b - 1) == 0 for b in bits)
    assert len(set(bits)) == len(bits)


@pytest.mark.parametrize("name, words", [
    ("STATUS_NONFINITE", "non-finite"), ("STATUS_OVERLAP", "overlap"), ("STATUS_BOX_TOO_SMALL", "smaller than two"),
])
def test_each_status_bit_raises_its_own_message(name, words):
    with pytest.raises(SimulationError, match=words) as info:
        raise_for_status(getattr(_core, name), step=12, dt=1e-5)
    assert info.value.step == 12 and info.value.status == getattr(_core, name)
    raise_for_status(_core.STATUS_OK, step=1, dt=1e-5)  # no-op


def test_slot_vectors_have_the_kernel_sizes(tiny_packing):
    st = tiny_packing.state
    assert st.box.shape == (B_NSIZE,) and st.count.shape == (I_NSIZE,)
    assert BoxControl().rows.shape == (2, _core.C_NSIZE)
    assert contact_sums(st, tiny_packing.material, with_contacts=False).sums.shape == (_core.S_NSIZE,)
    slots = [getattr(_core, n) for n in dir(_core) if n.startswith("S_") and n != "S_NSIZE"]
    assert sorted(slots) == list(range(_core.S_NSIZE))


def test_kernel_writes_the_stress_and_step_slots_python_reads(tiny_packing):
    """box[B_SXX], box[B_SYY] after an advance are the contact stress that the
    measurement recomputes from the contacts, and count[I_STEP] the steps.
    Without the dashpot the forces do not depend on the velocities, which the
    kernel's last force evaluation saw half a kick earlier than the
    measurement does."""
    p = tiny_packing.copy()
    p.material = p.material.model_copy(update={"gamma_p": 0.0})
    kernel = Kernel(p.state, p.material, p.numerics)
    control = BoxControl().strain(0, p.state.Lx, 0.0, 1e-3, 0.0, 20 * kernel.dt, "linear")
    kernel.advance(37, control)
    assert p.state.count[I_STEP] == tiny_packing.state.count[I_STEP] + 37
    sigma = stress_tensor(p.state, p.material)
    np.testing.assert_allclose(p.state.box[[B_SXX, B_SYY]], np.diag(sigma), rtol=1e-12)
    values = measure(p.state, p.material, (tiny_packing.state.Lx, tiny_packing.state.Ly), 0.0)
    assert values["Lx"] == p.state.box[B_LX] and values["Ly"] == p.state.box[B_LY]
    assert values["eps_xx"] > 0 and values["eps_yy"] == 0.0  # x compressed by the strain leg (slot C_DEPS)


def test_state_refuses_box_of_wrong_layout():
    st = State.new(np.array([[0.1, 0.1], [0.3, 0.3]]), np.array([0.01, 0.01]), np.ones(2), 1.0, 1.0)
    data = st.arrays()
    data["box"] = np.zeros(B_NSIZE + 1)
    from solver.errors import PackingFileError

    with pytest.raises(PackingFileError, match="box"):
        State.from_arrays(data)


LAW = dict(k=1e4, gamma_p=0.29, gamma_b=0.03, clip=False, max_overlap=0.1, k_t=2857.0, gamma_t=0.07,
           mu=0.5, gamma_r=0.015)


def test_contact_law_fields_are_taken_by_name():
    """Swapping two arguments of the same type (k_t and gamma_t) cannot go
    unnoticed: every field is keyword-only and lands in its own slot."""
    assert _core.ContactLaw(**LAW).as_dict() == dict(LAW, tangential_affine=True)
    swapped = dict(LAW, k_t=LAW["gamma_t"], gamma_t=LAW["k_t"])
    assert _core.ContactLaw(**swapped).as_dict()["k_t"] == LAW["gamma_t"]
    with pytest.raises(TypeError):
        _core.ContactLaw(*LAW.values())  # positional arguments are refused


@pytest.mark.parametrize("cls, fields", [
    ("ContactLaw", LAW),
    ("Stepping", dict(dt=1e-5, skin=2e-3, r_max=7e-3)),
])
def test_misnamed_or_missing_field_raises(cls, fields):
    make = getattr(_core, cls)
    make(**fields)
    name = next(iter(fields))
    with pytest.raises(TypeError, match=name):
        make(**{k: v for k, v in fields.items() if k != name})  # missing
    with pytest.raises(TypeError, match="typo"):
        make(**fields, typo=1.0)  # misnamed


def test_frictional_law_without_tangential_spring_is_refused():
    with pytest.raises(ValueError, match="k_t"):
        _core.ContactLaw(**dict(LAW, k_t=0.0))
    _core.ContactLaw(**dict(LAW, k_t=0.0, mu=0.0))  # frictionless: k_t unused


def test_kernel_law_is_the_material_field_by_field():
    m = Material(mu=0.3, k_t=1234.0, gamma_t=0.05, gamma_r=0.02)
    law = contact_law(m).as_dict()
    assert (law["k"], law["gamma_p"], law["gamma_b"], law["clip"]) == (m.k, m.gamma_p, m.gamma_b, m.clip_attractive)
    assert (law["k_t"], law["gamma_t"], law["mu"], law["gamma_r"]) == (1234.0, 0.05, 0.3, 0.02)


def test_buffers_of_inconsistent_length_name_the_array(tiny_packing):
    s = tiny_packing.state
    arrays = dict(pos=s.pos, vel=s.vel, acc=s.acc, ref=s.ref, radius=s.radius, invm=s.invm, omega=s.omega,
                  alpha=s.alpha, ids=s.ids)
    _core.Particles(**arrays)
    with pytest.raises(ValueError, match="omega has length"):
        _core.Particles(**dict(arrays, omega=s.omega[:-1].copy()))
    with pytest.raises(TypeError):
        _core.Particles(**arrays, pair_i=s.pair_i)
    with pytest.raises(ValueError, match="ctrl has shape"):
        _core.Box(box=s.box.copy(), ctrl=np.zeros((2, _core.C_NSIZE - 1)))
    with pytest.raises(ValueError, match="box has length"):
        _core.Box(box=np.zeros(_core.B_NSIZE + 1), ctrl=BoxControl().rows)
    with pytest.raises(ValueError, match="dtype mismatch"):  # float ids: refused, not reinterpreted
        _core.Particles(**dict(arrays, ids=s.ids.astype(float)))
