"""Neighbour search against an O(n^2) brute-force oracle (freud-style
exhaustive tests), including boxes only 2-3 cutoffs wide and particles on
edges and corners, and validity of the Verlet list during deformation."""

import numpy as np
import pytest

from solver.config import Material, Numerics, TestConfig, StrainLeg
from solver.errors import SimulationError
from oracles import brute_force_pairs
from solver.kernels import BoxControl, Kernel, contact_sums
from solver.simulation import Simulation
from solver.state import _PAIR_ARRAYS, B_SXX, I_PENDING, I_REBUILDS, I_STASHED, State

MAT = Material()
NUM = Numerics()
SKIN = NUM.skin * MAT.d_mean
CUT = 2 * MAT.r_max + SKIN


def listed_pairs(state):
    """Pairs of the kernel's list as original-id pairs (i < j)."""
    i = state.ids[state.pair_i[: state.npairs]]
    j = state.ids[state.pair_j[: state.npairs]]
    pairs = list(zip(np.minimum(i, j).tolist(), np.maximum(i, j).tolist()))
    assert len(pairs) == len(set(pairs)), "a pair is listed twice"
    return set(pairs)


def random_config(rng, n, Lx, Ly, edges=False):
    pos = np.column_stack([rng.uniform(0, Lx, n), rng.uniform(0, Ly, n)])
    if edges:
        special = [(0.0, 0.0), (0.0, Ly * 0.5), (Lx * 0.5, 0.0),
                   (np.nextafter(Lx, 0), np.nextafter(Ly, 0)), (np.nextafter(Lx, 0), 0.0),
                   (0.0, np.nextafter(Ly, 0)), (Lx * 0.999999, Ly * 1e-7)]
        pos[: len(special)] = special
    radius = rng.uniform(MAT.r_min, MAT.r_max, n)
    return pos, radius


@pytest.mark.parametrize("chunks", [1, 3])
@pytest.mark.parametrize("cutoffs", [(2.05, 2.05), (2.5, 3.0), (3.0, 2.2), (4.7, 6.3), (12.0, 9.5)])
def test_list_equals_brute_force(cutoffs, chunks):
    """Row-ordered cells (one walk range) and the folded cell rows of a
    walk split into ranges (``_chunked``) list the same pairs as the oracle."""
    rng = np.random.default_rng(int(100 * cutoffs[0] + cutoffs[1]))
    Lx, Ly = cutoffs[0] * CUT, cutoffs[1] * CUT
    for trial in range(25):
        n = int(rng.integers(8, 60))
        pos, radius = random_config(rng, n, Lx, Ly, edges=trial % 2 == 0)
        st = State.new(pos, radius, np.ones(n), Lx, Ly, capacity=4)  # tiny: exercises growth
        _chunked(Kernel(st, MAT, NUM), chunks).build()
        oracle = brute_force_pairs(pos, radius, Lx, Ly, SKIN)
        assert listed_pairs(st) == oracle


def test_split_walk_keeps_every_pair_within_a_few_cell_rows(small_packing):
    """The regression the folded cell order fixes: in row order the pairs
    across the periodic seam in y join the first cell row to the last, so
    the first range of a split walk sent forces to (and zeroed and added in
    a halo of) nearly the whole packing at every step.  Folded, the rows on
    either side of every row are at most two rows away in memory: j - i
    stays below four rows' worth of particles (two rows up, one along the
    row's own wrap in x, and one for the cell's own extent), the seam
    included.  The walk's forces are those of the row-ordered list up to
    round-off (another order of the same sums)."""
    from solver.protocols import tile

    tall = tile(small_packing, 1, 4).state  # a dense packing of many cell rows
    Lx, Ly = tall.Lx, tall.Ly
    pos, radius = tall.wrapped_positions(), tall.radius
    folded, rows = tall.copy(), tall.copy()
    _chunked(Kernel(folded, MAT, NUM), 4).build()
    Kernel(rows, MAT, NUM).build()
    assert listed_pairs(folded) == listed_pairs(rows) == brute_force_pairs(pos, radius, Lx, Ly, SKIN)
    ncy = int(Ly / CUT)
    per_row = np.bincount(np.minimum((pos[:, 1] / Ly * ncy).astype(int), ncy - 1), minlength=ncy)
    reach = lambda st: int((st.pair_j[: st.npairs] - st.pair_i[: st.npairs]).max())  # noqa: E731
    assert reach(folded) < 4 * per_row.max()
    assert reach(rows) > (ncy - 2) * per_row.min()  # the seam, in row order
    k_rows, k_folded = Kernel(rows, MAT, NUM), _chunked(Kernel(folded, MAT, NUM), 4)
    k_rows.ready(), k_folded.ready()
    force = lambda st, k: st.by_id(k.force)  # noqa: E731
    scale = np.abs(k_rows.force).max()
    assert scale > 0
    assert np.abs(force(rows, k_rows) - force(folded, k_folded)).max() <= 1e-12 * scale


def test_list_equals_brute_force_unwrapped_input():
    """Positions outside the box (unwrapped by many periods) give the same list."""
    rng = np.random.default_rng(5)
    Lx, Ly = 3.3 * CUT, 2.4 * CUT
    pos, radius = random_config(rng, 40, Lx, Ly)
    st = State.new(pos, radius, np.ones(40), Lx, Ly)
    st.pos[:] = pos + rng.integers(-5, 6, size=pos.shape) * [Lx, Ly]
    Kernel(st, MAT, NUM).build()
    assert listed_pairs(st) == brute_force_pairs(pos, radius, Lx, Ly, SKIN)


def test_box_below_two_cutoffs_is_refused():
    st = State.new([[0.01, 0.01], [0.02, 0.02]], [MAT.r_min] * 2, [1.0, 1.0], 1.9 * CUT, 5 * CUT)
    with pytest.raises(SimulationError, match="two neighbour cutoffs"):
        Kernel(st, MAT, NUM).build()


def test_contacts_stay_exact_during_shear(small_packing):
    """At every record of a fast pure shear, the kernel's contacts equal the
    brute-force contacts: the displacement criterion never misses a pair."""
    sim = Simulation(small_packing, TestConfig(
        legs=[StrainLeg(d_eps_xx=0.08, d_eps_yy=-0.08, duration=0.05),
              StrainLeg(d_eps_xx=-0.03, d_eps_yy=0.05, duration=0.03)], n_records=40))
    st = sim.state
    checked = 0
    for stop in sim.record_steps[1:]:
        sim.run(stop_after_step=stop)
        cs = contact_sums(st, small_packing.material)
        got = set(zip(np.minimum(st.ids[cs.contact_i], st.ids[cs.contact_j]).tolist(),
                      np.maximum(st.ids[cs.contact_i], st.ids[cs.contact_j]).tolist()))
        pos = st.by_id(st.wrapped_positions())
        want = brute_force_pairs(pos, st.by_id(st.radius), st.Lx, st.Ly, 0.0)
        assert got == want
        checked += 1
    assert checked == 40
    assert st.count[I_REBUILDS] > 5  # the list was rebuilt along the way


def _shear(kernel, state, control, chunks, steps):
    for _ in range(chunks):
        kernel.advance(steps, control)


@pytest.mark.parametrize("mu", [0.0, 0.5])
def test_run_resumed_after_list_overflows_equals_normal_run(small_packing, mu):
    """A run whose neighbour list starts with no spare room overflows inside
    ``advance`` at later rebuilds: the step is left half done (pending), and
    with friction the stashed spring history waits across the list growth.
    Resumed, it equals the run with room to spare bit for bit (positions,
    velocities, spins, box, counters and every spring)."""
    mat = Material(mu=mu)
    base = small_packing.state.copy()
    kernel = Kernel(base, mat, NUM)
    T = 3000 * kernel.dt
    t0 = base.step * kernel.dt
    # a slow isotropic compression: the list only gains pairs, so a list with no spare
    # room overflows at a later rebuild whatever the rounding of the build
    control = BoxControl().strain(0, base.Lx, 0.0, 0.01, t0, T).strain(1, base.Ly, 0.0, 0.01, t0, T)
    kernel.advance(300, control)  # load the springs before the list is squeezed
    runs, grows = [], []
    for tight in (False, True):
        state = base.copy()
        if tight:
            for name in _PAIR_ARRAYS:
                setattr(state, name, getattr(state, name)[: state.npairs].copy())
        kernel = Kernel(state, mat, NUM)
        kernel.rebuild_every_step = True  # every step a chance to overflow, and a stash with friction
        if tight:
            grow = kernel._grow

            def recording_grow():
                grows.append((int(state.count[I_PENDING]), int(state.count[I_STASHED])))
                grow()

            kernel._grow = recording_grow
        _shear(kernel, state, control, 9, 300)
        runs.append(state)
    normal, tight = runs
    assert (1, int(mu > 0)) in grows, grows  # an overflow inside advance, with the stash held if frictional
    assert tight.pair_i.shape[0] > normal.npairs >= 0
    for name in ("pos", "vel", "acc", "ref", "omega", "alpha", "ids", "box", "count", "pair_start"):
        assert np.array_equal(getattr(normal, name), getattr(tight, name)), name
    npairs = normal.npairs
    for name in _PAIR_ARRAYS:
        assert np.array_equal(getattr(normal, name)[:npairs], getattr(tight, name)[:npairs]), name
    if mu > 0:
        assert np.count_nonzero(normal.pair_xi[:npairs]) > 100  # the history was real


@pytest.mark.parametrize("chunks", [1, 5])
@pytest.mark.parametrize("mu", [0.0, 0.5])
def test_vector_walk_gives_the_scalar_walks_bits(small_packing, mu, chunks):
    """The AVX2 walks (four pairs per vector) evaluate each pair with the
    scalar law's expressions and add the forces, torques and stress sums in
    the scalar walks' order: a stress-controlled compression and a shear,
    serial and split into parallel ranges, give the same bits either way.
    (A build without AVX2 runs the scalar walks both times.)"""
    from solver import _core

    mat = Material(mu=mu)
    runs = []
    try:
        for vector in (True, False):
            _core.set_vector_walk(vector)
            state = small_packing.state.copy()
            kernel = _chunked(Kernel(state, mat, NUM), chunks)
            kernel.invalidate()
            box_mass = 1e-3 * float(state.mass.sum())
            kernel.advance(300, BoxControl().stress(0, 150.0, box_mass, 1.0).stress(1, 120.0, box_mass, 1.0))
            T = 300 * kernel.dt
            t0 = state.step * kernel.dt
            kernel.advance(300, BoxControl().strain(0, state.Lx, 0.0, 0.01, t0, T).strain(1, state.Ly, 0.0, -0.01, t0, T))
            runs.append(state)
    finally:
        _core.set_vector_walk(True)
    for name in ("pos", "vel", "acc", "omega", "alpha", "box", "count", "pair_xi", "pair_slip"):
        assert np.array_equal(getattr(runs[0], name), getattr(runs[1], name)), name
    if mu > 0:
        assert np.count_nonzero(runs[0].pair_slip) > 0  # the Coulomb branch was taken
        assert np.count_nonzero(runs[0].pair_xi) > 100


@pytest.mark.parametrize("chunks", [1, 5])
@pytest.mark.parametrize("mu", [0.0, 0.5])
def test_one_call_gives_the_bits_of_single_steps(small_packing, mu, chunks):
    """Inside one ``advance`` call the vector walk shares its bookkeeping
    with the sweep after it (the sweep zeroes the accumulators and writes
    the walk's records; with one range it also adds the walk's own sums; a
    rebuild in between makes the walk re-pack and re-zero); a call of one
    step runs the passes one by one.  A shear of 600 steps with list
    rebuilds in it gives the same bits either way, serial and in parallel
    ranges, forces and torques included."""
    mat = Material(mu=mu)
    runs = []
    for calls in (1, 600):
        state = small_packing.state.copy()
        kernel = _chunked(Kernel(state, mat, NUM), chunks)
        T = 600 * kernel.dt
        t0 = state.step * kernel.dt
        control = BoxControl().strain(0, state.Lx, 0.0, 0.06, t0, T).strain(1, state.Ly, 0.0, -0.06, t0, T)
        rebuilds = int(state.count[I_REBUILDS])
        for _ in range(calls):
            kernel.advance(600 // calls, control)
        assert state.count[I_REBUILDS] - rebuilds >= 2  # the records went stale inside the call
        runs.append((state, kernel.force.copy(), kernel.torque.copy()))
    (a, fa, ta), (b, fb, tb) = runs
    law = kernel._law().as_dict()
    for name in ("pos", "vel", "acc", "omega", "alpha", "box", "count", "pair_xi", "pair_slip"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(fa, fb) and np.array_equal(ta, tb)
    assert np.abs(fa).max() > 0
    # the sweeps inside a call do not store the accelerations: a call that returns at a
    # step boundary has written those of its last forces (eq. 2, damping on the velocity
    # of the half step, v = v_half + a dt/2, so a = (f - gamma_b v) / m / (1 - gamma_b dt / 2m);
    # with friction the rotation's, I = m r^2 / 2)
    half = 0.5 * kernel.dt
    acc = (fa - law["gamma_b"] * a.vel) * a.invm[:, None] / (1 - law["gamma_b"] * half * a.invm[:, None])
    assert np.allclose(a.acc, acc, rtol=1e-12, atol=1e-12 * np.abs(acc).max())
    if mu > 0:
        alpha = ((ta * 2 * a.invm / a.radius**2 - 2 * law["gamma_r"] * a.invm * a.omega)
                 / (1 - 2 * law["gamma_r"] * a.invm * half))
        assert np.allclose(a.alpha, alpha, rtol=1e-12, atol=1e-12 * np.abs(alpha).max())


def test_vector_walk_reads_the_pair_radii_of_a_list_it_did_not_build(small_packing):
    """The vector walk reads r_i + r_j with the list (``Kernel.pair_rs``,
    written at each build).  A list built by another kernel on the same
    state (here: B shears it, rebuilding and re-sorting it) is recognised
    and its radii filled in: kernel A then continues exactly as a fresh
    scalar-walk kernel on a copy of that state does."""
    from solver import _core

    mat = Material()
    state = small_packing.state.copy()
    a = Kernel(state, mat, NUM)
    a.advance(20, BoxControl())
    b = Kernel(state, mat, NUM)
    T = 1500 * b.dt
    t0 = state.step * b.dt
    b.advance(1500, BoxControl().strain(0, state.Lx, 0.0, 0.02, t0, T).strain(1, state.Ly, 0.0, -0.02, t0, T))
    n = state.npairs
    stale = a.pair_rs[:n] != state.radius[state.pair_i[:n]] + state.radius[state.pair_j[:n]]
    assert stale.any()  # A's own radii no longer fit the list
    copy = state.copy()
    a.advance(30, BoxControl())
    assert np.array_equal(a.pair_rs[:n], state.radius[state.pair_i[:n]] + state.radius[state.pair_j[:n]])
    try:
        _core.set_vector_walk(False)
        Kernel(copy, mat, NUM).advance(30, BoxControl())
    finally:
        _core.set_vector_walk(True)
    for name in ("pos", "vel", "acc", "box", "count"):
        assert np.array_equal(getattr(state, name), getattr(copy, name)), name


def _chunked(kernel, chunks):
    """Walk the packing as ``chunks`` parallel particle ranges (the split the
    kernel uses from PARALLEL_MIN_PARTICLES on), whatever its size."""
    kernel.halo = np.zeros((chunks, 3 * kernel.state.n if chunks > 1 else 0))
    return kernel


@pytest.mark.parametrize("mu", [0.0, 0.5])
def test_parallel_walk_gives_the_same_bits_on_any_thread_count(small_packing, mu):
    """The split of a large packing into particle ranges is fixed by n, not
    by the thread count, and the ranges' sums are added in range order: a
    run on one thread and on two gives bit-identical states.  Its forces
    differ from the serial walk's only by round-off (another grouping of the
    same sums)."""
    from solver import _core

    mat = Material(mu=mu)
    runs = []
    before = _core.max_threads()
    try:
        for threads in (1, 2):
            _core.set_num_threads(threads)
            state = small_packing.state.copy()
            kernel = _chunked(Kernel(state, mat, NUM), 5)
            T = 400 * kernel.dt
            t0 = state.step * kernel.dt
            kernel.advance(400, BoxControl().strain(0, state.Lx, 0.0, 0.01, t0, T).strain(1, state.Ly, 0.0, -0.01, t0, T))
            runs.append(state)
    finally:
        _core.set_num_threads(before)
    for name in ("pos", "vel", "acc", "omega", "box", "count", "pair_xi"):
        assert np.array_equal(getattr(runs[0], name), getattr(runs[1], name)), name
    serial, parallel = small_packing.state.copy(), small_packing.state.copy()
    Kernel(serial, mat, NUM).invalidate()
    k_serial, k_parallel = Kernel(serial, mat, NUM), _chunked(Kernel(parallel, mat, NUM), 5)
    k_serial.invalidate(), k_parallel.invalidate()
    k_serial.ready(), k_parallel.ready()
    # regrouping a sum of m terms changes it by at most about 2 m eps times the sum of
    # their magnitudes: the bound per particle, from its own contacts (a net force can be
    # far smaller than the contact forces it balances, so max |acc| is no scale); the split
    # walk's cell rows are folded, so the same particles lie in another memory order
    cs = contact_sums(serial, mat)
    nc = cs.n_contacts
    magnitude = np.hypot(cs.contact_data[:nc, 3], cs.contact_data[:nc, 4])
    total = np.zeros(serial.n)
    np.add.at(total, cs.contact_i[:nc], magnitude)
    np.add.at(total, cs.contact_j[:nc], magnitude)
    eps = np.finfo(float).eps
    bound = (2 * (cs.contacts_per_particle + 1) * eps * total * serial.invm)[:, None] + 4 * eps * np.abs(serial.acc)
    assert np.all(np.abs(serial.by_id(serial.acc) - parallel.by_id(parallel.acc)) <= serial.by_id(bound))
    assert abs(serial.box[B_SXX] - parallel.box[B_SXX]) <= 1e-12 * abs(serial.box[B_SXX])
