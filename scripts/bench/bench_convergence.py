"""Converged rheology near jamming: eta_r, Z, Z_mu against the time step (issue 7, section 3).

For each scene (phi, sigma/sigma0), integrator, ``disp_max`` and independent start (packing
seed), a run is sheared from its random packing by ``--warmup`` strain, then measured over
``--window`` strain.  Every run is one JSON file in ``docs/bench/convergence/`` written when it
finishes, so the study resumes: finished runs are skipped.  ``report``
(bench_convergence_report.py) aggregates them into ``docs/bench/convergence_summary.json``,
``docs/convergence.md`` and ``docs/figures/convergence_eta.png``.

Averages over the measuring window (per-step series of the simulator):

* ``eta_t``: the time average of eta_r(t) = sigma / gamma_dot(t);
* ``eta_g``: sigma / <gamma_dot>_t = sigma * T / Delta gamma, which is also the strain average
  of eta_r(gamma) under stress control (the two are the same integral);
* ``Z``, ``Z_mu``: strain-weighted averages of the per-step contact numbers (2 contacts / N);
* ``prevalence``: the node-label statistic, the fraction of particles with a frictional contact,
  averaged over observations every 0.05 strain (``observe`` does not change the trajectory),
  and ``sliding_fraction``, the fraction of frictional contacts at their Coulomb cap;
* blocks of ``--block`` strain give a within-run standard error; the error quoted across starts
  is the standard error of the per-start window means (independent starts).

The binding step limit is read off the steps taken: a step whose dt equals the contacts'
caps (``Simulator.policy.dt_stable``, normal modes, and ``.dt_spring``, the sticking-spring
cap of ``SimConfig.spring_dt_fraction``) was set by the springs, any other by ``disp_max`` (or by
landing on a requested strain, at most one step per observation).  ``--spring-dt-fraction``
sweeps the cap ('none' = the old rule, dt set by disp_max alone).

Usage::

    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 nohup python scripts/bench/bench_convergence.py run \
        --workers 1 > convergence.log &
    python scripts/bench/bench_convergence.py report
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from fcn_common.fileio import atomic_write_text  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench_convergence_report
from bench_convergence_report import write_report  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_OUT = ROOT / "docs" / "bench" / "convergence"
OUT = DEFAULT_OUT
SCENES = {  # name: SimConfig overrides (N = 400, mu_s = 0.5, CLM F0 = 1, automatic kn)
    "phi0.76_s10": dict(phi=0.76, stress=10.0),
    "phi0.76_s100": dict(phi=0.76, stress=100.0),
    "phi0.80_s10": dict(phi=0.80, stress=10.0),
    "phi0.80_s100": dict(phi=0.80, stress=100.0),
}
BASE = dict(n_particles=400, mu_s=0.5, mu_r=0.0, critical_load=1.0)
DISP_MAX = (4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4)
SEEDS = (11, 12, 13)


def run_path(scene, integrator, dm, seed, frac=None) -> Path:
    cap = "" if frac is None else f"_cap{frac:g}"
    return OUT / f"{scene}_{integrator}_dm{dm:g}{cap}_seed{seed}.json"


def one_run(scene, integrator, dm, seed, frac, warmup, window, block,
            label_interval=0.05) -> dict:
    from fcn_env import SimConfig, Simulator

    extra = {} if frac is None else {"spring_dt_fraction": frac}
    if frac is None and "spring_dt_fraction" in SimConfig.__dataclass_fields__:
        extra = {"spring_dt_fraction": None}
    # "euler_implicit": Euler with the sticking tangential springs implicit
    if integrator == "euler_implicit":
        extra["springs"] = "implicit"
    cfg = SimConfig(**BASE, **SCENES[scene], integrator=integrator.removesuffix("_implicit"),
                    disp_max=dm, seed=seed, **extra)
    # resumable: after the warm-up and after every block the simulator and the accumulators
    # are checkpointed beside the result file; a restarted run continues from there
    ck_sim = run_path(scene, integrator, dm, seed, frac).with_suffix(".partial.h5")
    ck_acc = ck_sim.with_suffix(".json")
    if ck_sim.exists() and ck_acc.exists():
        sim = Simulator.load(ck_sim)
        acc = _upgrade(json.loads(ck_acc.read_text()), sim)
    else:
        sim = Simulator(cfg)
        c0 = time.process_time()
        sim.advance(strain=warmup)
        sim.rheology(clear=True)
        acc = dict(cpu_warmup=time.process_time() - c0, cpu_window=0.0, t_start=sim.time,
                   g_start=sim.strain, steps0=sim.steps, blocks=[], jammed=False,
                   sums=[], prevalence=[], sliding=[])
        _checkpoint(sim, acc, ck_sim, ck_acc)
    n_blocks = int(round(window / block))
    n_sub = max(1, int(round(block / label_interval)))
    while len(acc["blocks"]) < n_blocks and not acc["jammed"]:
        c1 = time.process_time()
        tb, gb = sim.time, sim.strain
        for _sub in range(n_sub):
            res = sim.advance(strain=block / n_sub)
            obs = sim.observe()
            acc["prevalence"].append(float(np.mean(obs.node_labels)))
            st = np.asarray(obs.contact_states)
            acc["sliding"].append(float(np.mean(st[st >= 2] == 3)) if np.any(st >= 2) else 0.0)
            if res["jammed"]:
                acc["jammed"] = True
                break
        acc["sums"].append(_block_sums(sim, tb, gb, sim.rheology(clear=True)))
        acc["blocks"].append(dict(eta_g=float(sim.target_stress * (sim.time - tb)
                                              / (sim.strain - gb)) if sim.strain > gb
                                  else float("inf")))
        acc["cpu_window"] += time.process_time() - c1
        _checkpoint(sim, acc, ck_sim, ck_acc)
    blocks, jammed = acc["blocks"], acc["jammed"]
    prevalence, sliding = acc["prevalence"], acc["sliding"]
    g_start, steps0 = acc["g_start"], acc["steps0"]
    tot = {k: sum(b[k] for b in acc["sums"]) for k in _SUM_KEYS}
    stable = float(sim.policy.dt_stable)
    strain_done = tot["dg"]
    return dict(
        scene=scene, integrator=integrator, disp_max=dm, seed=seed, spring_dt_fraction=frac,
        n_particles=int(sim.config.n_particles),
        dt_spring_cap=float(sim.policy.dt_spring), warmup=warmup,
        window=window, block=block, jammed=jammed, strain_measured=strain_done,
        strain_at_window_start=float(g_start),  # < warmup: shear-jammed during the warm-up
        eta_t=tot["eta_dt"] / tot["dt_ok"] if tot["dt_ok"] > 0 else None,
        eta_g=float(sim.target_stress * tot["dt"] / strain_done) if strain_done > 0 else None,
        blocks=blocks,
        Z=tot["Z_dg"] / strain_done if strain_done > 0 else None,
        Z_mu=tot["Zm_dg"] / strain_done if strain_done > 0 else None,
        prevalence=float(np.mean(prevalence)) if prevalence else None,
        sliding_fraction=float(np.mean(sliding)) if sliding else None,
        steps=int(sim.steps - steps0),
        spring_bound_fraction=tot["n_bound"] / tot["n"] if tot["n"] else 0.0,
        dt_stable=stable, cpu_warmup=acc["cpu_warmup"], cpu_window=acc["cpu_window"],
        cpu_per_strain=acc["cpu_window"] / strain_done if strain_done > 0 else None,
        kn=cfg.kn_value, date=time.strftime("%Y-%m-%d %H:%M"),
        # the arrest monitor (fcn_env.arrest): a jammed run is a confirmed arrest; every slow
        # episode that met the criterion and flowed again is listed
        jam_confirm_windows=int(sim.config.jam_confirm_windows),
        arrest_state=sim.arrest.state,
        strain_at_arrest=sim.arrest.summary()["strain_at_arrest"],
        arrest_window_strains=list(sim.arrest.window_strains),
        resumed_episodes=[dataclasses.asdict(e) for e in sim.arrest.episodes])


_SUM_KEYS = ("dg", "dt", "dt_ok", "eta_dt", "Z_dg", "Zm_dg", "n_bound", "n")


def _block_sums(sim, tb, gb, rh) -> dict:
    """Sums over one block's steps from the per-step series ``rh`` (block start tb, gb), so a
    checkpoint carries a few numbers per block instead of the series."""
    g = np.concatenate([[gb], rh["strain"]])
    t = np.concatenate([[tb], rh["time"]])
    dg, dt = np.diff(g), np.diff(t)
    rate = dg / np.where(dt > 0, dt, np.nan)
    eta_step = sim.target_stress / rate
    ok = np.isfinite(eta_step) & (dt > 0)
    cap = min(float(sim.policy.dt_stable), float(sim.policy.dt_spring))
    return dict(dg=float(dg.sum()), dt=float(dt.sum()), dt_ok=float(dt[ok].sum()),
                eta_dt=float(np.sum(eta_step[ok] * dt[ok])),
                Z_dg=float(np.sum(np.asarray(rh["Z"]) * dg)),
                Zm_dg=float(np.sum(np.asarray(rh["Z_mu"]) * dg)),
                n_bound=int(np.isclose(dt, cap, rtol=1e-9, atol=0.0).sum()), n=int(dt.size))


def _upgrade(acc, sim) -> dict:
    """A checkpoint written by the first version (full per-step series) as block sums."""
    if "series" in acc:
        series = acc.pop("series")
        acc["sums"] = []
        tb, gb = acc["t_start"], acc["g_start"]
        for k in range(len(series["strain"])):
            rh = {key: np.asarray(series[key][k]) for key in series}
            acc["sums"].append(_block_sums(sim, tb, gb, rh))
            if rh["strain"].size:
                tb, gb = float(rh["time"][-1]), float(rh["strain"][-1])
    return acc


def _checkpoint(sim, acc, ck_sim, ck_acc):
    ck_sim.parent.mkdir(parents=True, exist_ok=True)
    sim.save(ck_sim)  # atomic
    atomic_write_text(ck_acc, json.dumps(acc))


def _job(scene, integrator, dm, seed, frac, warmup, window, block):
    p = run_path(scene, integrator, dm, seed, frac)
    if p.exists():
        return json.loads(p.read_text())
    res = one_run(scene, integrator, dm, seed, frac, warmup, window, block)
    OUT.mkdir(parents=True, exist_ok=True)
    atomic_write_text(p, json.dumps(res, indent=1))
    for q in (p.with_suffix(".partial.h5"), p.with_suffix(".partial.json")):
        q.unlink(missing_ok=True)
    return res


def _fracs(given, integrator):
    """The spring_dt_fraction values to run for one integrator (None = no cap)."""
    if given is None:
        given = ["none"] if integrator == "euler_implicit" else ["1.0"]
    return [None if f == "none" else float(f) for f in given]


def cmd_run(a):
    from joblib import Parallel, delayed

    jobs = [(sc, integ, dm, seed, fr) for sc in a.scenes for integ in a.integrators
            for fr in _fracs(a.spring_dt_fraction, integ) for dm in a.disp_max
            for seed in a.seeds]
    todo = [j for j in jobs if not run_path(*j[:4], j[4]).exists()]
    print(f"{len(jobs)} runs, {len(jobs) - len(todo)} done, {len(todo)} to go", flush=True)
    gen = Parallel(n_jobs=a.workers, return_as="generator")(
        delayed(_job)(*j, a.warmup, a.window, a.block) for j in todo)
    for k, r in enumerate(gen, 1):
        print(f"[{k}/{len(todo)}] {r['scene']} {r['integrator']} dm={r['disp_max']:g} "
              f"cap={r.get('spring_dt_fraction')} "
              f"seed={r['seed']}: eta_g={r['eta_g']} Z_mu={r['Z_mu']} jammed={r['jammed']} "
              f"{r['cpu_per_strain'] or float('nan'):.1f} CPU-s/strain, "
              f"spring-bound {r['spring_bound_fraction'] or 0.0:.2f}",
              flush=True)


def cmd_report(a):
    """Aggregate the runs in ``OUT`` (bench_convergence_report.write_report)."""
    write_report(OUT, OUT.resolve() == DEFAULT_OUT.resolve(), BASE["n_particles"])


def main(argv=None):
    global OUT
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("command", choices=["run", "report"])
    ap.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    ap.add_argument("--integrators", nargs="+", default=["euler"],
                    choices=["euler", "euler_implicit", "predictor_corrector"],
                    help="euler_implicit: Euler with springs='implicit' (the sticking "
                         "tangential springs by linearised backward Euler)")
    ap.add_argument("--disp-max", nargs="+", type=float, default=list(DISP_MAX))
    ap.add_argument("--seeds", nargs="+", type=int, default=list(SEEDS))
    ap.add_argument("--spring-dt-fraction", nargs="+", default=None,
                    help="values of SimConfig.spring_dt_fraction ('none': no spring time cap); "
                         "default: 'none' for euler_implicit (its springs are not capped, and "
                         "its committed runs are filed under 'none'), 1.0 for the others")
    ap.add_argument("--warmup", type=float, default=1.0)
    ap.add_argument("--window", type=float, default=2.0)
    ap.add_argument("--block", type=float, default=0.5)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--n-particles", type=int, default=400)
    ap.add_argument("--out", default=str(OUT), help="folder of the per-run JSON files")
    a = ap.parse_args(argv)
    OUT = Path(a.out)
    BASE["n_particles"] = a.n_particles
    (cmd_run if a.command == "run" else cmd_report)(a)


if __name__ == "__main__":
    main()
