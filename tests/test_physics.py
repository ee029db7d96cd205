"""Closed-form and conservation checks of the simulator (tolerances stated per test).

Validation (against something the code under test does not compute): the two-sphere squeeze
against its closed form, isolated particles against the undisturbed flow (eta_r = 1), a pair
through the Lees–Edwards boundary against the same pair inside, the Coulomb and critical-load
caps and the contact laws against their formulas, the power balance (the imposed stress's work
rate against the dissipation computed from the velocities and the resistance, at the stress the
sample was sheared at and at two others), the orders of convergence of the integrators on a
smooth problem (``test_integrator_orders_on_the_smooth_squeeze``).

Consistency checks (hold by construction: they catch bookkeeping slips, not wrong physics):
``test_stress_control_consistency_every_step_and_symmetric_stress`` (sigma_xy equals the target
the solver enforces, the total equals the sum it is built from, rate sigma_H + sigma_C = target
is the equation the rate is solved from), same seed same trajectory, bit-identical continuation.
"""

import numpy as np
import pytest

from fcn_env import SimConfig, Simulator, contacts, hydro
from fcn_env.observables import SIX_PI

BOX = (40.0, 40.0)


def quiescent(**kw):
    base = dict(n_particles=2, phi=0.1, control="rate", shear_rate=0.0, mu_s=0.0,
                critical_load=1.0, kn=1000.0)
    base.update(kw)
    return SimConfig(**base)


# --------------------------------------------------------------------------- two-sphere squeeze
@pytest.mark.parametrize("integrator,tol", [("euler", 5e-3), ("predictor_corrector", 2e-5)])
@pytest.mark.parametrize("a1,a2", [(1.0, 1.0), (1.0, 1.4)])
def test_two_sphere_squeeze_matches_closed_form(a1, a2, integrator, tol):
    """Equal and opposite forces F push two spheres together in a quiescent fluid.

    Along the line of centres: a1 U1 + X (U1-U2) = F, a2 U2 - X (U1-U2) = -F with
    X = a_eff^2/(h + delta abar), so dh/dt = -F c (h + delta abar)/(h + delta abar + a_eff),
    c = 1/a1 + 1/a2, and t(h) = [(h0 - h) + a_eff ln((h0 + d)/(h + d))]/(F c), d = delta abar.
    Tolerance in t(h) at disp_max = 2e-4 a: 5e-3 relative for Euler (first order, measured
    2.2e-3), 2e-5 for the predictor–corrector (second order, measured 4.5e-6).
    """
    F = 0.5
    h0 = 0.2
    delta = 1e-3
    pos = np.array([[10.0, 20.0], [10.0 + a1 + a2 + h0, 20.0]])
    cfg = quiescent(disp_max=2e-4, lub_delta=delta, integrator=integrator)
    sim = Simulator.from_arrays(cfg, pos, np.array([a1, a2]), BOX)
    sim.external_force[0, 0] = F
    sim.external_force[1, 0] = -F
    aeff = a1 * a2 / (a1 + a2)
    d = delta * (a1 + a2) / 2
    c = 1 / a1 + 1 / a2

    def t_exact(h):
        return ((h0 - h) + aeff * np.log((h0 + d) / (h + d))) / (F * c)

    for T in (0.2, 0.5, 1.0):
        sim.advance(time=T - sim.time)
        h = sim.pos[1, 0] - sim.pos[0, 0] - a1 - a2
        assert h > 0
        assert t_exact(h) == pytest.approx(sim.time, rel=tol)
        # no sideways motion or rotation
        assert abs(sim.pos[0, 1] - 20.0) < 1e-12 and abs(sim.angles).max() < 1e-12


# --------------------------------------------------------------------------- lone particle
@pytest.mark.parametrize("stress", [1.0, 10.0, 100.0])
def test_isolated_particles_follow_the_flow_with_eta_one(stress):
    """Far-apart particles: shear rate = sigma/sigma0, eta_r = 1, U' = 0, Omega = -rate/2 (1e-12)."""
    cfg = SimConfig(n_particles=2, phi=0.1, stress=stress)
    pos = np.array([[5.0, 5.0], [25.0, 30.0]])
    sim = Simulator.from_arrays(cfg, pos, np.array([1.0, 1.4]), BOX)
    r = sim.advance(strain=0.05)
    assert r["shear_rate"] == pytest.approx(stress, rel=1e-12)
    assert r["eta_r"] == pytest.approx(1.0, rel=1e-12)
    obs = sim.observe()
    assert obs.eta_r == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(obs.extra["velocities"], 0.0, atol=1e-12)
    # the particles moved affinely: x advanced by strain * y
    np.testing.assert_allclose(sim.pos[:, 0], (pos[:, 0] + 0.05 * pos[:, 1]) % BOX[0],
                               rtol=0, atol=1e-10)
    np.testing.assert_allclose(sim.angles, -0.5 * 0.05, rtol=1e-10)


# --------------------------------------------------------------------------- Lees–Edwards
def test_pair_across_lees_edwards_boundary_equals_pair_inside():
    """Same relative geometry inside the box and through the sheared y boundary: forces,
    velocities and stress agree to 1e-9 (relative)."""
    cfg = SimConfig(n_particles=2, phi=0.1, stress=10.0, kn=2000.0, mu_s=0.5,
                    critical_load=0.0)
    radii = np.array([1.0, 1.4])
    rel = np.array([1.2, -2.0])  # r_j - r_i, overlapping slightly (|rel| = 2.332 < 2.4)
    inside = np.array([[15.0, 20.0], [15.0 + rel[0], 20.0 + rel[1]]])
    a = Simulator.from_arrays(cfg, inside, radii, BOX)
    strain = 0.37
    shift = (strain * BOX[1]) % BOX[0]
    # i just above y = 0; j's nearest image lies below the box: j sits at y + Ly, x + shift
    yi = 0.8
    across = np.array([[15.0, yi], [(15.0 + rel[0] + shift) % BOX[0], yi + rel[1] + BOX[1]]])
    b = Simulator.from_arrays(cfg, across, radii, BOX, strain=strain)
    oa, ob = a.observe(), b.observe()
    assert len(oa.contact_pairs) == len(ob.contact_pairs) == 1
    np.testing.assert_allclose(ob.normal_forces, oa.normal_forces, rtol=1e-9)
    np.testing.assert_allclose(ob.stress, oa.stress, rtol=1e-9, atol=1e-9)
    assert ob.shear_rate == pytest.approx(oa.shear_rate, rel=1e-9)
    # non-affine velocities agree (the image velocity offset is carried by the minimum image)
    np.testing.assert_allclose(ob.extra["velocities"], oa.extra["velocities"], rtol=1e-8,
                               atol=1e-10)
    # and stepping keeps them equal
    a.advance(strain=0.02)
    b.advance(strain=0.02)
    da = a.pos[1] - a.pos[0]
    db = b.pos[1] - b.pos[0]
    db[1] -= BOX[1]
    db[0] = (db[0] - b.shift + BOX[0] / 2) % BOX[0] - BOX[0] / 2
    np.testing.assert_allclose(db, da, atol=1e-9)


# --------------------------------------------------------------------------- contacts
def sheared(n=120, phi=0.78, strain=0.15, **kw):
    base = dict(n_particles=n, phi=phi, stress=10.0, seed=3)
    base.update(kw)
    sim = Simulator(SimConfig(**base))
    sim.advance(strain=strain)
    return sim


@pytest.mark.parametrize("F0", [1.0, 0.0])
def test_coulomb_cap_and_critical_load(F0):
    """|F_T| <= mu_s (F_N - F0) for frictional contacts (1e-12), equality when sliding,
    no tangential force and state 1 below the critical load."""
    mu = 0.2
    sim = sheared(mu_s=mu, critical_load=F0)
    obs = sim.observe()
    ft = np.linalg.norm(obs.tangential_forces, axis=1)
    fn = obs.normal_forces
    st = obs.contact_states
    assert set(np.unique(st)) <= {1, 2, 3}
    fric = st >= 2
    assert fric.any() and (st == 3).any()
    np.testing.assert_array_less(ft[fric], mu * (fn[fric] - F0) * (1 + 1e-12) + 1e-15)
    np.testing.assert_allclose(ft[st == 3], mu * (fn[st == 3] - F0), rtol=1e-10)
    # Critical Load Model: frictional exactly when F_N > F0
    np.testing.assert_array_equal(fric, fn > F0)
    assert np.all(ft[~fric] == 0)
    if F0 > 0:
        assert (~fric).any()
    # node labels: particles with at least one frictional contact
    lab = np.zeros(sim.n, dtype=np.int8)
    lab[obs.contact_pairs[fric].ravel()] = 1
    np.testing.assert_array_equal(obs.node_labels, lab)
    np.testing.assert_array_equal(obs.edge_labels, fric.astype(np.int8))


def test_critical_load_threshold_two_particles():
    """Two disks pressed together: below F0 the contact is frictionless, above it frictional."""
    for F, expect in ((0.5, 1), (2.0, 2)):
        cfg = quiescent(mu_s=0.5, kn=100.0, disp_max=1e-3)
        pos = np.array([[10.0, 20.0], [12.001, 20.0]])
        sim = Simulator.from_arrays(cfg, pos, np.array([1.0, 1.0]), BOX)
        sim.external_force[0, 0] = F
        sim.external_force[1, 0] = -F
        sim.advance(time=60.0)  # dashpot relaxation time X/kn ~ 2.5
        obs = sim.observe()
        assert obs.contact_states.tolist() == [expect]
        # static: spring balances the push, overlap = F / kn (1e-6)
        assert obs.normal_forces[0] == pytest.approx(F, rel=1e-6)


@pytest.mark.parametrize("law", ["lfdem", "unscaled"])
def test_contact_law_static_overlap_and_clm_threshold(law):
    """A small and a large disk pressed by F: the static overlap is F/(kn abar) under LF-DEM's
    law (abar = 1.2 here) and F/kn unscaled (1e-6); friction switches on above F0 = 1 either way."""
    abar = 1.2 if law == "lfdem" else 1.0
    for F, expect in ((0.5, 1), (2.0, 2)):
        cfg = quiescent(mu_s=0.5, kn=100.0, disp_max=1e-3, contact_law=law)
        pos = np.array([[10.0, 20.0], [12.401, 20.0]])
        sim = Simulator.from_arrays(cfg, pos, np.array([1.0, 1.4]), BOX)
        sim.external_force[0, 0] = F
        sim.external_force[1, 0] = -F
        sim.advance(time=80.0)
        obs = sim.observe()
        assert obs.contact_states.tolist() == [expect]
        dist = np.linalg.norm(sim.pos[1] - sim.pos[0])
        assert 2.4 - dist == pytest.approx(F / (100.0 * abar), rel=1e-6)
        assert obs.normal_forces[0] == pytest.approx(F, rel=1e-6)


@pytest.mark.parametrize("law", ["lfdem", "unscaled"])
def test_rolling_cap_and_no_net_rolling_force(law):
    """|F_R| <= mu_r F_N; the rolling term gives no force; its torques are equal and opposite
    with the reduced-radius lever (unscaled) and a_i, a_j times the quasi-force (lfdem)."""
    mu_r = 0.05
    sim = sheared(mu_s=0.5, mu_r=mu_r, critical_load=0.0, contact_law=law)
    obs = sim.observe()
    fr = np.linalg.norm(obs.rolling_forces, axis=1)
    fric = obs.contact_states >= 2
    assert (fr[fric] > 0).any()
    np.testing.assert_array_less(fr, mu_r * obs.normal_forces * (1 + 1e-12) + 1e-15)
    # the rolling term alone: zero force, equal and opposite torques
    m = len(sim.pairlist.pairs)
    from fcn_env.neighbors import pair_separations

    dx, dy, r, _ = pair_separations(sim.pos, sim.pairlist.pairs, sim.Lx, sim.Ly, sim.shift)
    out = []
    for roll in (True, False):
        F = np.zeros(3 * sim.n)
        args = (np.zeros(m), np.zeros((m, 2)), np.zeros((m, 2)), np.zeros(m, np.int8),
                np.zeros(m, np.int8), np.zeros((2, 2)))
        contacts.contact_forces(sim.radii, sim.pairlist.pairs, dx, dy, r, sim.state.xi.copy(), sim.state.psi.copy(),
                                sim.kn, sim.kt, sim.kr, 0.5, mu_r, 0.0, False, roll,
                                law == "lfdem", F, *args)
        out.append((F, args[2].copy()))
    d = (out[0][0] - out[1][0]).reshape(-1, 3)
    np.testing.assert_allclose(d[:, :2], 0, atol=1e-14)
    assert abs(d[:, 2]).max() > 0
    # expected torques from the quasi-forces, lever by lever
    fr = out[0][1]
    n = np.stack([dx, dy], 1) / r[:, None]
    nxr = n[:, 0] * fr[:, 1] - n[:, 1] * fr[:, 0]
    ai, aj = sim.radii[sim.pairlist.pairs[:, 0]], sim.radii[sim.pairlist.pairs[:, 1]]
    li, lj = (ai, aj) if law == "lfdem" else (2 * ai * aj / (ai + aj),) * 2
    want = np.zeros(sim.n)
    np.add.at(want, sim.pairlist.pairs[:, 0], li * nxr)
    np.add.at(want, sim.pairlist.pairs[:, 1], -lj * nxr)
    np.testing.assert_allclose(d[:, 2], want, rtol=1e-12, atol=1e-14 * abs(want).max())
    if law == "unscaled":
        assert abs(d[:, 2].sum()) < 1e-10 * abs(d[:, 2]).max()


# --------------------------------------------------------------------------- stress
def test_stress_control_consistency_every_step_and_symmetric_stress():
    """Consistency check (holds by construction): sigma_xy equals the target at every step
    (1e-10 relative), the stress tensor is symmetric and the parts add up to it.  That the
    imposed stress is the stress the suspension carries is validated by the power balance
    (``test_power_balance``), which does not use the stress computation."""
    sim = Simulator(SimConfig(n_particles=80, phi=0.76, stress=10.0, seed=1))
    targets = [10.0, 10.0, 50.0, 5.0]
    for tgt in targets:
        sim.target_stress = tgt
        for _ in range(5):
            sim.step()
            obs = sim.observe()
            assert obs.stress[0, 1] == pytest.approx(tgt, rel=1e-10)
            np.testing.assert_array_equal(obs.stress, obs.stress.T)
            total = sum(obs.stress_parts.values())
            np.testing.assert_allclose(total, obs.stress, rtol=1e-13, atol=1e-12)
            # the step's own bookkeeping gives the same identity
            assert obs.shear_rate * obs.extra["sigma_H"] + obs.extra["sigma_C"] == \
                pytest.approx(tgt / SIX_PI, rel=1e-10)


@pytest.mark.parametrize("mu_s", [0.0, 0.5])
def test_power_balance(mu_s):
    """target * rate * V = solvent + drag + lubrication dissipation + d(elastic)/dt: the work
    rate of the imposed stress against the dissipation computed from the velocities and the
    resistance functions (not from the stress), at the target the sample was sheared at (10)
    and at 50 and 2 set on the same configuration (stress control must meet any target).

    Frictionless: exact to 1e-10 relative (measured 3e-15).  With sliding friction the spring
    power is computed from the full contact slip, which includes the O(overlap * Omega) slip of
    a rigidly rotating contact that the strain-only forcing does not see: 1e-3 relative
    (measured 4e-6, 8e-7, 2e-5 at 10, 50, 2).
    """
    sim = sheared(n=100, phi=0.76, strain=0.1, mu_s=mu_s, critical_load=0.0)
    tol = 1e-10 if mu_s == 0 else 1e-3
    for target in (10.0, 50.0, 2.0):
        sim.target_stress = target
        obs = sim.observe()
        P_in = target / SIX_PI * obs.shear_rate * sim.volume
        D_solv, D_drag, D_lub, P_c = _power_terms(sim, obs)
        assert P_in == pytest.approx(D_solv + D_drag + D_lub - P_c, rel=tol), target
        assert D_lub > 0 and D_drag > 0


def _power_terms(sim, obs):
    """``(solvent, drag, lubrication dissipation, spring power)`` of an observation, from its
    velocities, the drag and the pair resistance functions (code units)."""
    U = obs.extra["velocities"].reshape(-1)
    gd = obs.shear_rate
    V = sim.volume
    ux, uy, om = U[0::3], U[1::3], U[2::3]
    D_solv = gd**2 * V / SIX_PI
    D_drag = np.sum(sim.radii * (ux**2 + uy**2) + 4 / 3 * sim.radii**3 * om**2)
    from fcn_env.neighbors import pair_separations

    dx, dy, r, _ = pair_separations(sim.pos, sim.pairlist.pairs, sim.Lx, sim.Ly, sim.shift)
    coef = np.array([hydro.pair_coefficients(sim.radii[i], sim.radii[j], r[p], 1e-3, 0.5)
                     for p, (i, j) in enumerate(sim.pairlist.pairs)])
    D_lub = hydro.lubrication_dissipation(sim.pairlist.pairs, dx, dy, r, coef, U, gd)
    # power delivered by the springs to the relative motion of the contacts
    P_c = 0.0
    for p, (i, j) in enumerate(obs.contact_pairs):
        k = np.nonzero((sim.pairlist.pairs[:, 0] == i) & (sim.pairlist.pairs[:, 1] == j))[0][0]
        n = np.array([dx[k], dy[k]]) / r[k]
        t = np.array([-n[1], n[0]])
        du = U[3 * i:3 * i + 2] - U[3 * j:3 * j + 2] + np.array([gd * dy[k], 0.0])
        P_c += obs.normal_forces[p] * n @ du
        oi, oj = U[3 * i + 2] - gd / 2, U[3 * j + 2] - gd / 2
        slip = du - (sim.radii[i] * oi + sim.radii[j] * oj) * t
        P_c += obs.tangential_forces[p] @ slip
    return D_solv, D_drag, D_lub, P_c


# --------------------------------------------------------------------------- reproducibility
def test_same_seed_same_trajectory():
    cfg = SimConfig(n_particles=60, phi=0.74, stress=10.0, seed=7)
    a, b = Simulator(cfg), Simulator(cfg)
    a.advance(strain=0.03)
    b.advance(strain=0.03)
    np.testing.assert_array_equal(a.pos, b.pos)
    c = Simulator(cfg.replace(seed=8))
    assert not np.array_equal(a.state.positions, c.state.positions)


@pytest.mark.parametrize("integrator", ["euler", "predictor_corrector"])
def test_checkpoint_continuation_is_bit_identical(tmp_path, integrator):
    cfg = SimConfig(n_particles=60, phi=0.76, stress=10.0, seed=2, mu_r=0.05,
                    integrator=integrator)
    a = Simulator(cfg)
    a.advance(strain=0.02)
    a.save(tmp_path / "ck.h5")
    a.advance(strain=0.03)
    b = Simulator.load(tmp_path / "ck.h5")
    b.advance(strain=0.03)
    np.testing.assert_array_equal(a.pos, b.pos)
    np.testing.assert_array_equal(a.angles, b.angles)
    np.testing.assert_array_equal(a.state.xi, b.state.xi)
    assert a.strain == b.strain and a.time == b.time and a.steps == b.steps


def test_load_refuses_incomplete_file(tmp_path):
    import h5py

    from fcn_env import SimulationError

    p = tmp_path / "bad.h5"
    with h5py.File(p, "w") as f:
        f.attrs["format"] = 2
    with pytest.raises(SimulationError, match="not a complete"):
        Simulator.load(p)
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    with pytest.raises(SimulationError, match="cannot open"):
        Simulator.load(tmp_path / "junk.h5")


# --------------------------------------------------------------------------- time step
def test_time_step_convergence():
    """Final positions after a fixed strain converge with disp_max: Euler at first order,
    predictor–corrector faster.  Errors against a fine predictor–corrector reference."""
    base = SimConfig(n_particles=40, phi=0.72, stress=10.0, seed=5, mu_s=0.0)
    ref = Simulator(base.replace(integrator="predictor_corrector", springs="explicit",
                                 disp_max=1.25e-4))
    ref.advance(strain=0.02)

    def err(integ, dm):
        s = Simulator(base.replace(integrator=integ, disp_max=dm))
        s.advance(strain=0.02)
        d = s.pos - ref.pos
        d -= np.round(d / s.Lx) * s.Lx
        return np.abs(d).max()

    e = {(i, dm): err(i, dm) for i in ("euler", "predictor_corrector") for dm in (4e-3, 2e-3, 1e-3)}
    for integ in ("euler", "predictor_corrector"):
        assert e[(integ, 4e-3)] > e[(integ, 2e-3)] > e[(integ, 1e-3)]
    # No order band here: contacts and the lubrication cut-off switch forces on and off, so
    # this scene is not in the asymptotic regime at these steps (Euler's order between
    # disp_max 2e-3 and 1e-3 measured 1.25, -0.14 and 0.13 for seeds 5, 6, 7); the orders are
    # checked where they are guaranteed, in test_integrator_orders_on_the_smooth_squeeze.
    assert e[("predictor_corrector", 1e-3)] < 0.5 * e[("euler", 1e-3)]


@pytest.mark.parametrize("integrator,order", [("euler", 1), ("predictor_corrector", 2)])
def test_integrator_orders_on_the_smooth_squeeze(integrator, order):
    """Order of convergence on a smooth problem: the two-sphere squeeze (no contact, the pair
    stays in the lubrication range), error of t(h) against its closed form after time 1 at
    disp_max 8e-4, 4e-4, 2e-4 a.  The error is C dm^p (1 + O(dm)), so log2 of successive
    error ratios is p + O(dm); the last step, cut to land on the time, adds a jitter of one
    step in ~100-400 (measured orders 1.008, 0.997 for Euler, 1.998, 1.990 for the
    predictor–corrector).  Bound: p within 0.05 (Euler) / 0.1 (predictor–corrector), many
    times that jitter and far from the other order (a corrector with unequal weights is first
    order); and the sign of Euler's error (an end-of-step velocity would be first order too,
    with the opposite sign)."""
    a1, a2, F, h0, delta = 1.0, 1.4, 0.5, 0.2, 1e-3
    aeff, d, c = a1 * a2 / (a1 + a2), delta * (a1 + a2) / 2, 1 / a1 + 1 / a2

    def rel_error(dm):
        pos = np.array([[10.0, 20.0], [10.0 + a1 + a2 + h0, 20.0]])
        sim = Simulator.from_arrays(quiescent(disp_max=dm, lub_delta=delta,
                                              integrator=integrator),
                                    pos, np.array([a1, a2]), BOX)
        sim.external_force[0, 0], sim.external_force[1, 0] = F, -F
        sim.advance(time=1.0)
        h = sim.pos[1, 0] - sim.pos[0, 0] - a1 - a2
        t_exact = ((h0 - h) + aeff * np.log((h0 + d) / (h + d))) / (F * c)
        return t_exact / sim.time - 1.0

    e = np.array([rel_error(dm) for dm in (8e-4, 4e-4, 2e-4)])
    p = np.log2(e[:-1] / e[1:])
    np.testing.assert_allclose(p, order, atol=0.05 if order == 1 else 0.1)
    if integrator == "euler":
        # explicit Euler moves with the start-of-step closing speed, the larger one (it falls
        # as the gap closes): the gap closes too fast, t_exact(h) > time
        assert np.all(e > 0)


def test_inert_rolling_friction_leaves_the_dynamics_alone():
    """mu_r = 1e-9 puts every rolling spring at its cap; that is a rolling flag, not tangential
    sliding, so neither the states nor the time step may change: the same steps to the same
    strain and positions within 1e-6 a of the mu_r = 0 run (the 1e-9 torques move them ~1e-9)."""
    runs = {}
    for mu_r in (0.0, 1e-9):
        sim = sheared(n=100, phi=0.76, strain=0.05, mu_s=0.5, mu_r=mu_r)
        runs[mu_r] = (sim, sim.observe())
    (a, oa), (b, ob) = runs[0.0], runs[1e-9]
    assert ob.rolling_at_cap.any() and not oa.rolling_at_cap.any()
    assert a.steps == b.steps
    np.testing.assert_array_equal(oa.contact_states, ob.contact_states)
    d = a.pos - b.pos
    d -= np.round(d / a.Lx) * a.Lx
    assert np.abs(d).max() < 1e-6
