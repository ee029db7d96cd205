"""Physics checks that can fail (issue 7 §2), each with its tolerance in the docstring.

Unlike the consistency checks elsewhere (sigma_xy equals the target because the shear rate is
solved from that equation, stress parts add up because the total is their sum), each test here
compares two independent computations: the production solver against a direct factorisation,
rate control against stress control, the neighbour list against brute force, a translated
system against the original.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from fcn_env import SimConfig, Simulator
from fcn_env.analysis import block_average
from fcn_env.graph import pairs_reference

#: spring_dt_fraction=None (the step rule without the spring cap): what these checks test does
#: not depend on the step rule, and the cap's 4-6x more steps would take them out of CI's budget
NO_CAP = dict(spring_dt_fraction=None)
SHEARED = dict(n_particles=100, phi=0.76, stress=10.0, seed=3, disp_max=2e-3, **NO_CAP)


# --------------------------------------------------------------------------- production solver
def test_auto_solver_residual_and_error_bound_every_solve():
    """solver='auto' (factor reuse + PCG), every solve of a sheared run (N = 100, strain 0.3):

    * true residual ||R X - B|| / ||B|| <= solver_rtol (1e-6) for every column (measured max
      9.996e-7 on PCG solves, 7e-15 on factorised ones);
    * the solution differs from a direct sparse solve of the same (R, B) by at most
      solver_rtol ||B|| / lambda_min(R_drag) (+1e-12 ||X||): R = drag + PSD pair matrices, so
      ||R^-1|| <= 1 / min_i min(a_i, 4/3 a_i^3) = 1 in code units.
    """
    sim = Simulator(SimConfig(**SHEARED))
    sim.advance(strain=0.1)
    rtol = sim.config.solver_rtol
    lam_min = float(min(sim.radii.min(), 4.0 / 3.0 * sim.radii.min() ** 3))
    orig = sim.solver.solve
    worst = {"pcg": 0.0, "factor": 0.0, "err": 0.0, "n_pcg": 0}

    def checked(data, B, X0=None):
        n_factor = sim.solver.n_factor
        X = orig(data, B, X0)
        A = sim.solver.matrix(data)
        Xd = spla.spsolve(A.tocsc(), np.asarray(B).T).T
        path = "factor" if sim.solver.n_factor > n_factor else "pcg"
        worst["n_pcg"] += path == "pcg"
        for c in range(2):
            bn = np.linalg.norm(B[c])
            if bn == 0:
                continue
            res = np.linalg.norm(A @ X[c] - B[c]) / bn
            worst[path] = max(worst[path], res)
            assert res <= rtol, (path, res)
            err = np.linalg.norm(X[c] - Xd[c])
            bound = rtol * bn / lam_min + 1e-12 * np.linalg.norm(Xd[c])
            assert err <= bound, (path, err, bound)
            worst["err"] = max(worst["err"], err / bound)
        return X

    sim.solver.solve = checked
    sim.advance(strain=0.2)
    assert worst["n_pcg"] > 100  # the reused-factor path was exercised
    assert worst["factor"] < 1e-10


def test_auto_solver_backs_off_after_cg_failures():
    """With ten-fold stiff springs the implicit spring term changes the matrix every step
    so much that the reused factor no longer preconditions (CG fails within 3 x
    refactor_iters iterations); after a failure the solver goes straight to the
    factorisation for 1, 2, 4, ... solves (at most MAX_BACKOFF) and tries CG again after
    them.  Checked on every solve of a short run: each result solves its own system (relative
    residual <= solver_rtol), failed CG attempts are followed by runs of direct solves, far
    fewer CG attempts are made than solves, and the back-off survives state_dict()."""
    from fcn_env.solver import ResistanceSolver

    sim = Simulator(SimConfig(n_particles=100, phi=0.76, stress=10.0, seed=3,
                              kn=10 * SimConfig(stress=10.0).kn_value))
    sim.advance(strain=0.3)
    solver, rtol = sim.solver, sim.config.solver_rtol
    orig = solver.solve
    log = []

    def checked(data, B, X0=None):
        before = (solver.n_factor, solver.cg_failures, solver.cg_iters)
        X = orig(data, B, X0)
        A = solver.matrix(data)
        for c in range(2):
            bn = np.linalg.norm(B[c])
            if bn:
                assert np.linalg.norm(A @ X[c] - B[c]) / bn <= rtol
        failed = solver.cg_failures > before[1]
        cg_ok = solver.n_factor == before[0]
        log.append("F" if failed else ("c" if cg_ok else "d"))
        return X

    solver.solve = checked
    sim.advance(strain=0.02)
    seq = "".join(log)
    assert seq.count("F") >= 3, seq  # the scene does defeat the stale factor
    # after every failure the next solve is direct (no CG attempt right after a failure)
    assert "FF" not in seq and "Fc" not in seq, seq
    attempts = seq.count("F") + seq.count("c")
    assert attempts < 0.5 * len(seq), seq
    assert solver._backoff <= ResistanceSolver.MAX_BACKOFF
    st = solver.state_dict()
    fresh = ResistanceSolver("auto", sim.config.refactor_iters, rtol)
    fresh.set_pattern(solver.indptr, solver.indices)
    fresh.load_state_dict(st)
    assert (fresh._backoff, fresh._direct_left) == (solver._backoff, solver._direct_left)


@pytest.mark.slow
def test_auto_and_direct_give_the_same_rheology():
    """Same packing, solver 'auto' against 'direct', N = 100, phi = 0.76, sigma/sigma0 = 10,
    strain 0.2 of warm-up then 0.8 measured in 4 blocks: eta_r and Z_mu agree within twice their
    combined block standard error (measured: eta_r 103.52 +- 14.67 vs
    103.54 +- 14.67, Z_mu 1.856 +- 0.129 both)."""
    out = {}
    for mode in ("auto", "direct"):
        sim = Simulator(SimConfig(**SHEARED, solver=mode))
        sim.advance(strain=0.2)
        sim.rheology(clear=True)
        sim.advance(strain=0.8)
        rh = sim.rheology()
        out[mode] = {k: block_average(rh["strain"], rh[k], 4)[:2] for k in ("eta_r", "Z_mu")}
    for k in ("eta_r", "Z_mu"):
        (ma, sa), (md, sd) = out["auto"][k], out["direct"][k]
        assert abs(ma - md) <= 2.0 * np.hypot(sa, sd), (k, out)


# --------------------------------------------------------------------------- rate control
@pytest.mark.slow
def test_rate_control_at_the_measured_rate_gives_back_the_imposed_stress():
    """Stress control (sigma = 10, kn = 1e4 set explicitly) measures <shear rate> = strain/time;
    rate control at that rate with the SAME kn must give <sigma_xy> = 10 within twice the combined
    standard error (5 strain blocks each; the stress run's relative error of eta_r enters too).

    Rate-independent scene (F0 = 0, phi = 0.72, N = 100): rigid-particle dynamics per unit strain
    is then the same under both controls, so sigma / <rate>_t (stress control) and
    <sigma>_t / rate (rate control) are both the strain average of eta_r and must agree; with the
    Critical Load Model they need not at N = 100 (docs/benchmarks/simulator_rate_control.md).  Measured:
    <sigma> = 10.47 +- 0.62 against 10 +- 1.0 (stress-run error)."""
    base = SimConfig(n_particles=100, phi=0.72, stress=10.0, seed=3, disp_max=2e-3, kn=1e4,
                     critical_load=0.0, **NO_CAP)
    s = Simulator(base)
    s.advance(strain=0.5)
    s.rheology(clear=True)
    g0, t0 = s.strain, s.time
    s.advance(strain=2.0)
    rate = (s.strain - g0) / (s.time - t0)
    rh = s.rheology()
    eta, eta_se, _ = block_average(rh["strain"], rh["eta_r"], 5)
    assert rate > 0 and not s.jammed
    r = Simulator(base.replace(control="rate", shear_rate=rate))
    assert r.config.kn_value == s.config.kn_value == 1e4
    r.advance(strain=0.5)
    r.rheology(clear=True)
    r.advance(strain=2.0)
    rr = r.rheology()
    assert np.allclose(rr["shear_rate"], rate)
    sigma = rr["eta_r"] * rr["shear_rate"]  # sigma / sigma0 (eta_r = sigma / (eta0 rate))
    mean, se, _ = block_average(rr["strain"], sigma, 5)
    combined = np.hypot(se, 10.0 * eta_se / eta)
    assert abs(mean - 10.0) <= 2.0 * combined, (mean, se, combined)


def test_rate_control_kn_follows_the_rate():
    """Automatic kn under rate control is kn_per_stress * max(shear_rate, 1) (documented in
    SimConfig): at the rate a sigma = 10 run flows with (~0.2) that is 1000, ten times softer
    than the 1e4 of stress control at sigma = 10."""
    assert SimConfig(stress=10.0).kn_value == 1e4
    assert SimConfig(control="rate", shear_rate=0.2).kn_value == 1e3
    assert SimConfig(control="rate", shear_rate=20.0).kn_value == 2e4


# --------------------------------------------------------------------------- neighbour list
@pytest.mark.parametrize("phi,skin", [(0.74, 0.4), (0.45, 2.0)])
def test_neighbour_list_and_contacts_during_long_shear(phi, skin):
    """Shear N = 80 (a cell grid of at least 4 x 4; phi = 0.74: contacts; phi = 0.45 with a skin of 2 a: nearly affine motion,
    so the strain term of the staleness rule must trigger the rebuilds) in a square box to strain 1.2 > Lx/Ly = 1, so the
    Lees–Edwards
    offset wraps; every 20 steps compare with brute force over all periodic images
    (fcn_env.graph.pairs_reference): every pair within the lubrication range is in the
    simulator's list, and the simulator's contacts are exactly the overlapping pairs
    (tolerance: exact set equality)."""
    sim = Simulator(SimConfig(n_particles=80, phi=phi, stress=10.0, seed=5, disp_max=2e-3,
                              skin=skin, **NO_CAP))
    cfg = sim.config
    checks = 0
    shifts = []
    while sim.strain < 1.2:
        for _ in range(20):
            sim.step(strain_goal=1.2)
        obs = sim.observe()  # applies the staleness rule the next step applies, then evaluates
        st = sim.state
        near, _dx, _dy, r = pairs_reference(st.positions, st.radii, st.box, st.shift,
                                            cfg.lub_max_gap)
        listed = {tuple(p) for p in sim.pairlist.pairs.tolist()}
        missing = [tuple(p) for p in near.tolist() if tuple(p) not in listed]
        assert not missing, f"strain {sim.strain:.3f}: pairs in range not listed: {missing}"
        over = near[r < st.radii[near[:, 0]] + st.radii[near[:, 1]]]
        assert {tuple(p) for p in over.tolist()} == {tuple(p) for p in
                                                     obs.contact_pairs.tolist()}
        checks += 1
        shifts.append(st.shift)
    assert sim.strain * sim.Ly > sim.Lx  # the offset wrapped at least once
    assert np.any(np.diff(shifts) < 0)
    assert checks > 20


# --------------------------------------------------------------------------- invariance
def _le_wrap(pos, box, shift):
    """Independent Lees–Edwards wrap (test-side): y into [0, Ly), x shifted by the offset."""
    lx, ly = box
    pos = pos.copy()
    k = np.floor(pos[:, 1] / ly)
    pos[:, 1] -= k * ly
    pos[:, 0] -= k * shift
    pos[:, 0] %= lx
    return pos


@pytest.mark.parametrize("frac", [0.37, 0.81])
def test_translation_in_y_under_lees_edwards(frac):
    """Shifting every particle by the same dy (through the sheared boundary, re-entering with
    the Lees–Edwards offset) changes nothing physical: non-affine velocities, stress and contact
    states equal the original's to 1e-9 relative; after 30 steps positions still agree to 1e-7 a
    once the shift and the extra affine advection (strain increment times dy, in x) are undone."""
    cfg = SimConfig(**SHEARED)
    warm = Simulator(cfg)
    warm.advance(strain=0.3)
    st = warm.state
    dy = frac * st.box[1]
    a = Simulator.from_arrays(cfg, st.positions, st.radii, st.box, strain=st.strain)
    moved = _le_wrap(st.positions + [0.0, dy], st.box, st.shift)
    b = Simulator.from_arrays(cfg, moved, st.radii, st.box, strain=st.strain)
    oa, ob = a.observe(), b.observe()
    ua, ub = oa.extra["velocities"], ob.extra["velocities"]
    np.testing.assert_allclose(ub, ua, rtol=0, atol=1e-9 * np.abs(ua).max())
    np.testing.assert_allclose(ob.stress, oa.stress, rtol=1e-9)
    assert ob.shear_rate == pytest.approx(oa.shear_rate, rel=1e-9)
    np.testing.assert_array_equal(ob.contact_pairs, oa.contact_pairs)
    np.testing.assert_array_equal(ob.contact_states, oa.contact_states)
    for _ in range(30):
        a.step()
        b.step()
    assert b.strain == pytest.approx(a.strain, rel=1e-9)
    # the translated system is advected by the extra affine velocity rate * dy in x
    back = _le_wrap(b.pos - [(b.strain - st.strain) * dy, dy], b.box, b.shift)
    d = back - a.pos
    d[:, 0] -= np.round(d[:, 0] / a.Lx) * a.Lx
    assert np.abs(d).max() < 1e-7


# --------------------------------------------------------------------------- integrators
def test_integrator_orders_on_a_smooth_many_body_scene():
    """N = 100 frictionless disks at phi = 0.4, time window 0.002 from the packing: no contact
    forms and no pair crosses the lubrication cutoff (checked), so the velocity field is smooth.
    Final-position errors against a predictor–corrector run at disp_max = 1e-5 fall with
    disp_max (4e-3 ... 5e-4) at order 1 for Euler (measured 0.96-0.99; asserted in [0.85, 1.15])
    and order 2 for the predictor–corrector (measured 1.92-2.00; asserted >= 1.8)."""
    base = SimConfig(n_particles=100, phi=0.4, stress=10.0, seed=3, mu_s=0.0, solver="direct")
    start = Simulator(base).state_dict()
    T = 0.002

    def run(cfg):
        s = Simulator(cfg)
        s.load_state_dict(start)
        lub0 = None
        while s.time < T - 1e-15:
            s.step(dt_limit=T - s.time)
            assert not np.any(s.pairlist.buf.cstate > 0), "a contact formed"
            lub = s.pairlist.pairs[s.pairlist.buf.coef[:, 0] != 0].tolist()
            assert lub0 is None or lub == lub0, "a pair crossed the lubrication cutoff"
            lub0 = lub
        return s.pos.copy()

    ref = run(base.replace(integrator="predictor_corrector", springs="explicit", disp_max=1e-5))
    for integ, lo, hi in (("euler", 0.85, 1.15), ("predictor_corrector", 1.8, 2.3)):
        errs = []
        for dm in (4e-3, 2e-3, 1e-3, 5e-4):
            d = run(base.replace(integrator=integ, disp_max=dm)) - ref
            errs.append(np.abs(d).max())
        orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
        assert np.all((orders >= lo) & (orders <= hi)), (integ, errs, orders)
