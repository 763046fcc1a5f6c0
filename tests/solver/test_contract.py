"""The kernel contract (status bits, box, counter, control and sum slots) is
defined once in solver/_core.pyx; Python reads it from there.  These tests
check that both sides agree in what they do, not just in numbers."""
import numpy as np
import pytest

from solver import _core
from solver.errors import SimulationError, raise_for_status
from solver.kernels import BoxControl, Kernel, contact_sums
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
