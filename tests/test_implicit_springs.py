"""Implicit (linearised backward-Euler) tangential springs: ``SimConfig(springs="implicit")``.

Each check compares independent computations, with its tolerance stated:

* an isolated sticking pair: the implicit slip rate against the closed form that follows from
  the explicit solve (Sherman–Morrison: the spring mode of relaxation time tau is damped to
  v / (1 + h / tau)), at steps far beyond the explicit stability limit h < 2 tau;
* a many-body scene: the total shear stress rebuilt from the solved velocities (lubrication
  virial + springs at their stretch after the step) equals the target: a consistency check of
  the implicit stress terms, which enter stress control;
* time-step convergence: from one sheared state, eta_g over a strain window with implicit
  springs at disp_max 2e-3 and 1e-3 against explicit Euler at a 4x finer cap (the reference);
  the positions converge at first order;
* a checkpoint continues bit-identically; bad input names the field.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from fcn_env import SimConfig, Simulator
from fcn_env.config import ConfigError
from fcn_env.solver import ResistanceSolver

BOX = (20.0, 20.0)


def _direct(sim):
    """A direct solver on the simulator's current pattern (leaves the run's solver alone)."""
    solver = ResistanceSolver("direct")
    solver.set_pattern(sim.pairlist.indptr, sim.pairlist.indices)
    return solver


def _pair_sim(springs="explicit"):
    """Two disks (a = 1, 1.4) overlapping by 1e-3 along a tilted axis, F0 = 0, mu_s = 10 (far
    from the Coulomb cap), no flow (rate control at rate 0)."""
    radii = np.array([1.0, 1.4])
    n = np.array([np.cos(0.4), np.sin(0.4)])
    pos = np.array([[10.0, 10.0], [10.0, 10.0]]) + np.outer([1.0, -1.0], 0.5 * (2.4 - 1e-3) * n)
    cfg = SimConfig(n_particles=2, phi=0.1, control="rate", shear_rate=0.0, mu_s=10.0,
                    critical_load=0.0, stress=10.0, springs=springs, spring_dt_fraction=None)
    sim = Simulator.from_arrays(cfg, pos, radii, BOX)
    return sim, n


def _slip_rate(sim, n, xi_t, h):
    """Tangential slip rate of the pair (along t = z x n) with stretch xi_t t, step h."""
    t = np.array([-n[1], n[0]])
    (p,) = np.flatnonzero((sim.pairlist.pairs[:, 0] == 0) & (sim.pairlist.pairs[:, 1] == 1))
    xi = sim.state.xi.copy()
    xi[p] = xi_t * t
    ev = sim.evaluate(xi, sim.state.psi.copy(), _direct(sim), spring_h=h)
    assert sim.pairlist.buf.cstate[p] == 2  # sticking
    return float(sim.pairlist.buf.slip[p] @ t), ev


@pytest.mark.parametrize("h_over_tau", [0.1, 1.0, 3.0, 100.0])
def test_isolated_pair_matches_sherman_morrison(h_over_tau):
    """Slip rate of a sticking pair with implicit springs over a step h equals
    v_exp / (1 + h / tau) with tau = -xi_t / v_exp from the explicit solve (relative 1e-9),
    so the stretch after the step, xi_t + h v, decays monotonically for every h (explicit
    Euler: xi_t (1 - h / tau), unstable for h > 2 tau)."""
    sim, n = _pair_sim("implicit")
    xi_t = 1e-4
    v_exp, _ = _slip_rate(sim, n, xi_t, 0.0)
    tau = -xi_t / v_exp
    assert tau > 0
    h = h_over_tau * tau
    v_imp, _ = _slip_rate(sim, n, xi_t, h)
    assert v_imp == pytest.approx(v_exp / (1.0 + h / tau), rel=1e-9)
    assert 0.0 < xi_t + h * v_imp < xi_t


def test_implicit_stress_terms_consistency():
    """Consistency check (stress control solves the rate from this very equation): with
    implicit springs the shear stress rebuilt from the solved velocities -- solvent, the
    lubrication virial at (U, rate) and the springs at their stretch after the step,
    xi + h * slip -- equals the target within 1e-9 relative.  mu_s = 10 keeps the stretched
    springs below their Coulomb cap, so the rebuilt forces are the ones the solve used."""
    from fcn_env import contacts, hydro
    from fcn_env.observables import SIX_PI

    cfg = SimConfig(n_particles=60, phi=0.78, stress=10.0, seed=5, mu_s=10.0, critical_load=0.0,
                    springs="implicit", spring_dt_fraction=None)
    sim = Simulator(cfg)
    sim.advance(strain=0.05)
    h = 3.0 * sim.policy.spring_taus[0]
    pl = sim.pairlist
    xi0 = sim.state.xi
    ev = sim.evaluate(xi0, sim.state.psi, _direct(sim), spring_h=h)
    b = pl.buf
    sticking = b.cstate == 2
    assert sticking.sum() >= 5
    xi1 = xi0 + h * b.slip * sticking[:, None]
    S_lub = hydro.lubrication_forces(pl.pairs, ev.dx, ev.dy, ev.r, b.coef, ev.U,
                                     ev.shear_rate, np.zeros((len(pl.pairs), 2)))
    m = len(pl.pairs)
    S_c = np.zeros((2, 2))
    st = np.zeros(m, dtype=np.int8)
    contacts.contact_forces(sim.radii, pl.pairs, ev.dx, ev.dy, ev.r, xi1, sim.state.psi,
                            sim.kn, sim.kt, sim.kr, cfg.mu_s, cfg.mu_r, cfg.critical_load, True,
                            False, True, np.zeros(3 * sim.n), np.zeros(m), np.zeros((m, 2)),
                            np.zeros((m, 2)), st, np.zeros(m, dtype=np.int8), S_c)
    assert np.array_equal(st[sticking], b.cstate[sticking])  # nobody reached the cap
    V = sim.volume
    sigma = (ev.shear_rate / SIX_PI - 0.5 * (S_lub[0, 1] + S_lub[1, 0]) / V
             - 0.5 * (S_c[0, 1] + S_c[1, 0]) / V)
    assert sigma * SIX_PI == pytest.approx(cfg.stress, rel=1e-9)


def _restart(state, **kw):
    base = dict(n_particles=100, phi=0.78, stress=10.0, seed=3, mu_s=0.5, critical_load=1.0)
    sim = Simulator(SimConfig(**base, **kw))
    st = {**state, "simulator": {**state["simulator"],
                                 "config": json.dumps(sim.config.to_dict())}}
    sim.load_state_dict(st)
    t0, g0 = sim.time, sim.strain
    sim.advance(strain=0.05)
    return sim, sim.target_stress * (sim.time - t0) / (sim.strain - g0)


def _periodic_dev(a, b, box):
    d = a - b
    d -= np.asarray(box) * np.round(d / np.asarray(box))
    return float(np.abs(d).max())


@pytest.fixture(scope="module")
def sheared_state():
    base = dict(n_particles=100, phi=0.78, stress=10.0, seed=3, mu_s=0.5, critical_load=1.0)
    sim = Simulator(SimConfig(**base, disp_max=2e-3, spring_dt_fraction=1.0, springs="explicit"))
    sim.advance(strain=0.3)
    return sim.state_dict()


def test_time_step_convergence_against_fine_explicit(sheared_state):
    """N = 100, phi = 0.78, sigma/sigma0 = 10, CLM, from one state sheared by 0.3, over a
    further 0.05 of strain.  Reference: explicit Euler, disp_max 5e-4, spring cap 0.25 tau_t
    (measured eta_g 315.0).  Implicit springs at disp_max 2e-3 / 1e-3 (measured 316.0 / 315.2,
    9-45x fewer steps than the reference): eta_g within 1.5 % / 0.75 %, and the positions'
    deviation from the reference shrinks when disp_max is halved (measured 6.1e-3 -> 7.5e-4 a).
    The explicit step rule without the cap at disp_max 2e-3 (measured 192) misses by > 20 %:
    the tolerance separates the schemes."""
    ref, eta_ref = _restart(sheared_state, disp_max=5e-4, spring_dt_fraction=0.25,
                            springs="explicit")
    box = ref.box
    imp2, eta2 = _restart(sheared_state, disp_max=2e-3, spring_dt_fraction=None,
                          springs="implicit")
    imp1, eta1 = _restart(sheared_state, disp_max=1e-3, spring_dt_fraction=None,
                          springs="implicit")
    _, eta_nocap = _restart(sheared_state, disp_max=2e-3, spring_dt_fraction=None,
                            springs="explicit")
    assert eta2 == pytest.approx(eta_ref, rel=0.015)
    assert eta1 == pytest.approx(eta_ref, rel=0.0075)
    assert abs(eta_nocap / eta_ref - 1.0) > 0.2
    assert _periodic_dev(imp1.pos, ref.pos, box) < _periodic_dev(imp2.pos, ref.pos, box)
    assert imp2.steps - sheared_state["simulator"]["steps"] < \
        (ref.steps - sheared_state["simulator"]["steps"]) / 5


@pytest.mark.parametrize("kw", [dict(springs="implicit", spring_dt_fraction=None),
                                dict(mu_s=0.0, mu_r=0.5)])  # implicit rolling springs alone
def test_checkpoint_continuation_is_bit_identical(tmp_path, kw):
    """Implicit springs carry the step the next solve assumes in the checkpoint."""
    cfg = SimConfig(n_particles=60, phi=0.78, stress=10.0, seed=2, **kw)
    a = Simulator(cfg)
    a.advance(strain=0.03)
    a.save(tmp_path / "ck.h5")
    b = Simulator.load(tmp_path / "ck.h5")
    assert b.state.spring_h == a.state.spring_h > 0
    a.advance(strain=0.02)
    b.advance(strain=0.02)
    assert np.array_equal(a.pos, b.pos) and a.strain == b.strain and a.steps == b.steps


def test_bad_springs_values_name_the_field():
    with pytest.raises(ConfigError, match="springs='semi'"):
        SimConfig(springs="semi")
    assert SimConfig().implicit_springs
    assert not SimConfig(integrator="predictor_corrector").implicit_springs
    assert not SimConfig(springs="explicit").implicit_springs
    with pytest.raises(ConfigError, match="springs.*integrator='euler'"):
        SimConfig(springs="implicit", integrator="predictor_corrector")


def test_step_never_exceeds_the_assumed_step_and_follows_the_ladder():
    """Every step of an implicit run is at most the step h its solve assumed (1e-15 relative),
    and h moves by whole rungs of SPRING_H_RATIO (up by one rung, or down to the rung just
    above the free step): next_spring_h against its definition."""
    from fcn_env.timestep import SPRING_H_RATIO, next_spring_h

    q = SPRING_H_RATIO
    assert next_spring_h(1.0, 2.0, 0.5) == pytest.approx(q)  # one rung up at most
    assert next_spring_h(1.0, 1.05, 0.5) == 1.0  # inside the rung: unchanged
    h = next_spring_h(1.0, 0.3, 0.5)  # down to the rung just above 0.3
    assert h >= 0.3 and h / q < 0.3 and np.log(h / 0.5) / np.log(q) == pytest.approx(
        round(np.log(h / 0.5) / np.log(q)), abs=1e-9)
    sim = Simulator(SimConfig(n_particles=60, phi=0.78, stress=10.0, seed=4, springs="implicit",
                              spring_dt_fraction=None))
    grew = shrank = 0
    for _ in range(400):
        h = sim.state.spring_h
        dt = sim.step()
        assert dt <= h * (1 + 1e-15)
        grew += sim.state.spring_h > h
        shrank += sim.state.spring_h < h
    assert grew > 0 and shrank > 0  # the ladder is exercised both ways


def test_step_limits_name_the_binding_limit(sheared_state):
    """Simulator.step_limits counts each step under the limit that set its dt: with the explicit
    spring cap at phi = 0.78 the cap binds most steps; with implicit springs (mu_r = 0) the cap
    never binds; every step is counted once, and the last step of advance(strain=...) lands on
    the goal."""
    def run(**kw):
        base = dict(n_particles=100, phi=0.78, stress=10.0, seed=3, mu_s=0.5, critical_load=1.0)
        sim = Simulator(SimConfig(**base, disp_max=2e-3, **kw))
        sim.load_state_dict({**sheared_state, "simulator": {
            **sheared_state["simulator"], "config": json.dumps(sim.config.to_dict())}})
        sim.advance(strain=0.01)
        return sim, sim.steps - sheared_state["simulator"]["steps"]

    cap, n_cap = run(springs="explicit", spring_dt_fraction=1.0)
    imp, n_imp = run(springs="implicit")
    assert sum(cap.step_limits.values()) == n_cap and sum(imp.step_limits.values()) == n_imp
    assert cap.step_limits.get("spring_cap", 0) > 0.5 * n_cap
    assert "spring_cap" not in imp.step_limits
    assert imp.step_limits.get("goal", 0) >= 1
    assert set(imp.step_limits) <= {"disp_max", "disp_max_slip", "normal_mode", "spring_h",
                                    "goal"}
