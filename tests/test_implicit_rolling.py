"""Implicit (linearised backward-Euler) rolling springs: ``SimConfig(rolling_springs=...)``.

Each check compares independent computations, with its tolerance stated:

* an isolated pair rolling without slip: the implicit rolling rate against the closed form of
  the exact linearised backward Euler that follows from the explicit solve (Sherman–Morrison:
  v / (1 + h / tau)), at steps far beyond the explicit limit; exact for equal levers (unscaled
  law), close for LF-DEM's unequal levers, where the step uses their mean (contacts module);
* a many-body scene: the velocities of the solve against a dense solve of the exact
  linearisation built here from the formula (non-symmetric under LF-DEM's levers);
* time-step convergence: from one sheared state, eta_g over a strain window with implicit
  rolling springs against explicit rolling springs under a fine cap;
* dataset keys: the new field leaves every mu_r = 0 key alone; bad input names the field.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from fcn_env import SimConfig, Simulator
from fcn_env.config import ConfigError
from fcn_env.geometry import min_image_array
from fcn_env.solver import ResistanceSolver

BOX = (20.0, 20.0)


def _direct(sim):
    solver = ResistanceSolver("direct", rtol=1e-13)
    solver.set_pattern(sim.pairlist.indptr, sim.pairlist.indices)
    return solver


def _pair_sim(contact_law):
    """Two disks (a = 1, 1.4) overlapping by 1e-3, F0 = 0, mu_s = 0, mu_r = 10 (far from the
    rolling cap), no flow (rate control at rate 0)."""
    radii = np.array([1.0, 1.4])
    n = np.array([np.cos(0.4), np.sin(0.4)])
    pos = np.array([[10.0, 10.0], [10.0, 10.0]]) + np.outer([1.0, -1.0], 0.5 * (2.4 - 1e-3) * n)
    cfg = SimConfig(n_particles=2, phi=0.1, control="rate", shear_rate=0.0, mu_s=0.0, mu_r=10.0,
                    critical_load=0.0, stress=10.0, rolling_springs="implicit",
                    contact_law=contact_law, spring_dt_fraction=None)
    return Simulator.from_arrays(cfg, pos, radii, BOX), n


def _roll_rate(sim, n, psi_t, h):
    t = np.array([-n[1], n[0]])
    (p,) = np.flatnonzero((sim.pairlist.pairs[:, 0] == 0) & (sim.pairlist.pairs[:, 1] == 1))
    psi = sim.state.psi.copy()
    psi[p] = psi_t * t
    sim.evaluate(sim.state.xi.copy(), psi, _direct(sim), spring_h=h)
    b = sim.pairlist.buf
    assert b.cstate[p] >= 2 and b.rcap[p] == 0  # frictional, rolling spring below its cap
    return float(b.roll[p] @ t)


@pytest.mark.parametrize("h_over_tau", [0.1, 1.0, 3.0, 100.0])
def test_isolated_pair_matches_sherman_morrison(h_over_tau):
    """Rolling rate of a pair with implicit rolling springs over a step h against the exact
    linearised backward Euler, v_exp / (1 + h / tau) with tau = -psi_t / v_exp from the explicit
    solve: equal to round-off under the unscaled law (equal levers a_ij); under LF-DEM's levers
    (1 and 1.4, replaced by their mean in the increment) within 1 % at h = 0.1 tau and 10 % at
    any h (measured 0.6 % and 6.6 % at 100 tau).  Either way the stretch after the step decays
    monotonically for every h (explicit Euler: unstable beyond 2 tau)."""
    for law, tol in (("unscaled", 1e-9), ("lfdem", 0.01 if h_over_tau <= 0.1 else 0.1)):
        sim, n = _pair_sim(law)
        psi_t = 1e-4
        v_exp = _roll_rate(sim, n, psi_t, 0.0)
        tau = -psi_t / v_exp
        assert tau > 0
        h = h_over_tau * tau
        v_imp = _roll_rate(sim, n, psi_t, h)
        assert v_imp == pytest.approx(v_exp / (1.0 + h / tau), rel=tol), law
        assert 0.0 < psi_t + h * v_imp < psi_t


def _dense_exact_system(sim, h):
    """The matrix of the exact linearisation, dense: the evaluation's matrix (R, implicit
    tangential springs and the rolling increment with the mean lever) plus the unequal-lever
    part c (l_i - l_j)/2 [1, 1]^T e^T of every implicit rolling spring (LF-DEM's law)."""
    import scipy.sparse as sp

    pl = sim.pairlist
    b = pl.buf
    A = sp.csc_matrix((b.data, pl.indices, pl.indptr), shape=(3 * sim.n,) * 2).toarray()
    if not sim.model.lfdem:
        return A
    for p, (i, j) in enumerate(pl.pairs):
        if b.cstate[p] < 2 or b.rcap[p] or not sim.state.psi[p].any():
            continue
        ai, aj = sim.radii[i], sim.radii[j]
        c = h * sim.kr * 0.5 * (ai + aj) * 2 * ai * aj / (ai + aj)
        d = 0.5 * (ai - aj)
        for row in (3 * i + 2, 3 * j + 2):
            A[row, 3 * i + 2] += c * d
            A[row, 3 * j + 2] -= c * d
    return A


@pytest.mark.parametrize("law,tol", [("unscaled", 1e-10), ("lfdem", 0.03)])
def test_solve_against_dense_exact_linearisation(law, tol):
    """N = 60, phi = 0.76, mu_s = 0.5, mu_r = 1, a sheared state, h = 3 tau_r: the velocities of
    the solve against a dense LU solve of the exact linearised system (max-norm relative):
    to round-off under the unscaled law; within 3 % under LF-DEM's unequal levers (measured
    1.6 % and 1.8 % for U_H and U_C)."""
    cfg = SimConfig(n_particles=60, phi=0.76, stress=10.0, seed=5, mu_s=0.5, mu_r=1.0,
                    rolling_springs="implicit", contact_law=law)
    sim = Simulator(cfg)
    sim.advance(strain=0.05)
    h = 3.0 * sim.policy.spring_taus[1]
    pl = sim.pairlist
    ev = sim.evaluate(sim.state.xi, sim.state.psi, _direct(sim), spring_h=h)
    b = pl.buf
    rolling = (b.cstate >= 2) & (b.rcap == 0) & sim.state.psi.any(axis=1)
    unequal = sim.radii[pl.pairs[:, 0]] != sim.radii[pl.pairs[:, 1]]
    assert (rolling & unequal).sum() >= 5
    X = np.linalg.solve(_dense_exact_system(sim, h), np.vstack([b.F_E, b.F_C]).T).T
    assert np.abs(ev.U_H - X[0]).max() <= tol * np.abs(X[0]).max()
    assert np.abs(ev.U_C - X[1]).max() <= tol * np.abs(X[1]).max()


def test_rolling_springs_field_and_keys():
    from fcn_gnn.sample import sampling_key

    assert SimConfig(mu_r=0.1).implicit_rolling
    assert not SimConfig(mu_r=0.1, rolling_springs="explicit").implicit_rolling
    assert not SimConfig(mu_r=0.1, springs="explicit").implicit_rolling  # "auto" follows springs
    assert SimConfig(mu_r=0.1, springs="explicit", rolling_springs="implicit").implicit_rolling
    with pytest.raises(ConfigError, match="rolling_springs='semi'"):
        SimConfig(rolling_springs="semi")
    with pytest.raises(ConfigError, match="rolling_springs.*integrator='euler'"):
        SimConfig(rolling_springs="implicit", integrator="predictor_corrector")
    kw = dict(warmup_strain=1.0, frame_interval=0.05)
    # no rolling springs: the field is inert and hashes as if it did not exist
    k0 = {rs: sampling_key(SimConfig(mu_r=0.0, rolling_springs=rs), "steady", 20, **kw)
          for rs in ("auto", "explicit", "implicit")}
    assert len(set(k0.values())) == 1
    k1 = {rs: sampling_key(SimConfig(mu_r=0.1, rolling_springs=rs), "steady", 20, **kw)
          for rs in ("auto", "explicit", "implicit")}
    assert k1["explicit"] != k1["auto"] and k1["explicit"] != k1["implicit"]
    # a stored config without the field was made with explicit rolling springs
    d = SimConfig(mu_r=0.1).to_dict()
    del d["rolling_springs"]
    assert SimConfig.from_stored(d).rolling_springs == "explicit"
    assert json.dumps(SimConfig().to_dict())  # still serialisable


def _deviation(a, b):
    """Largest minimum-image distance between the positions of two runs at the same strain."""
    return float(np.abs(min_image_array(a.pos - b.pos, a.box, a.shift)).max())


def test_time_step_convergence_against_fine_explicit():
    """N = 100, phi = 0.76, sigma/sigma0 = 10, mu_s = mu_r = 0.5, CLM, from one state sheared by
    0.3 (explicit rolling springs), over a further 0.05 of strain.  Reference: explicit rolling
    springs at disp_max 5e-4 and a spring cap of 0.25 tau (measured eta_g 173.35, 6970 steps).
    Implicit rolling springs at disp_max 2e-3 / 1e-3 (measured 172.48 / 172.89, 289 / 553
    steps): eta_g within 1 % / 0.5 %, and the positions' deviation from the reference shrinks
    when disp_max is halved (measured 1.5e-3 -> 7.6e-4 a).  Explicit rolling springs without
    the cap at 2e-3 (measured 101.5) miss by > 20 %: the tolerance separates the schemes."""
    base = dict(n_particles=100, phi=0.76, stress=10.0, seed=3, mu_s=0.5, mu_r=0.5,
                critical_load=1.0)
    sim = Simulator(SimConfig(**base, disp_max=2e-3, rolling_springs="explicit"))
    sim.advance(strain=0.3)
    state = sim.state_dict()

    def restart(**kw):
        s = Simulator(SimConfig(**base, **kw))
        s.load_state_dict({**state, "simulator": {**state["simulator"],
                                                  "config": json.dumps(s.config.to_dict())}})
        t0, g0, n0 = s.time, s.strain, s.steps
        s.advance(strain=0.05)
        return s, s.target_stress * (s.time - t0) / (s.strain - g0), s.steps - n0

    ref, eta_ref, n_ref = restart(disp_max=5e-4, spring_dt_fraction=0.25,
                                  rolling_springs="explicit")
    imp2, eta2, n2 = restart(disp_max=2e-3)
    imp1, eta1, _ = restart(disp_max=1e-3)
    _, eta_nocap, _ = restart(disp_max=2e-3, rolling_springs="explicit", spring_dt_fraction=None)
    assert imp2.config.implicit_rolling and "spring_cap" not in imp2.step_limits
    assert eta2 == pytest.approx(eta_ref, rel=0.01)
    assert eta1 == pytest.approx(eta_ref, rel=0.005)
    assert abs(eta_nocap / eta_ref - 1.0) > 0.2
    assert _deviation(imp1, ref) < _deviation(imp2, ref)
    assert n2 < n_ref / 10
