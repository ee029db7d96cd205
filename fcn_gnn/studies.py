"""The paper's learning studies as data: which conditions to sample, train on and test on.

A study is a grid of *conditions*; each condition is one simulated state point (a full
:class:`fcn_env.SimConfig` but for its packing seed), a sampling protocol and the packing seeds
of its independent starts.  Training conditions use seeds ``TRAIN_SEEDS`` (400 graphs: 20
starts x 20 frames, split 320 / 80 by start); test conditions use ``TEST_SEEDS`` (80 graphs:
4 starts x 20 frames), disjoint from every training start, so no test graph shares a packing
with a training graph (:func:`check_disjoint` enforces it).

The sampling of a condition is fixed here, and the cache key of its data (``fcn_gnn.sample``)
follows from it: changing a value below orphans the data sampled so far.

Protocol (paper scale, DESIGN.md section 6 and the paper-studies issue):

* N = 400, bidisperse 1 : 1.4, LF-DEM contact law, the simulator's converged default time
  stepping (``CONVERGED``: implicit tangential springs, ``disp_max = 2e-3``; eta_r within its
  standard error of the finest runs at phi = 0.76, docs/convergence.md).  Until 2026-12-15
  ``phi_sigma`` and ``mu_r`` were sampled with the old rule (explicit springs without the
  spring time-step cap), 3-4 % richer in frictional contacts and with eta_r 22 % low at
  phi = 0.76, sigma/sigma0 = 10; their data now carry other cache keys, so the runner samples
  and trains them again (a finished job records the keys of its data).  Steady state after a
  warm-up strain of 1, a frame every 0.05 of strain.
* ``phi_sigma``: CLM (F0 = 1), mu_s = 0.5, mu_r = 0; train at phi = 0.70 and 0.80, each at
  sigma/sigma0 = 5, 10, 50, 100; test at phi = 0.70 ... 0.80 at the training stress.
* ``mu_s``: rate-independent (F0 = 0), sigma/sigma0 = 10; train at mu_s = 0.01 at phi = 0.70,
  0.76, 0.80 and at mu_s = 10 at phi = 0.70, 0.76 (0.5 at phi = 0.80); test at mu_s = 0.01,
  0.1, 0.5, 1, 10 at the training phi.
* ``mu_r``: F0 = 0, phi = 0.70, mu_s = 0.5; train at mu_r = 0 and 0.01; test at mu_r = 0, 0.01,
  0.05, 0.1, 0.5.
* ``strain``: F0 = 0, phi = 0.76, mu_s = 0.5; training frames from independent starts sheared
  from rest to gamma = 0.04 and, separately, to gamma = 1 (transient mode: one frame per start);
  test frames at gamma = 0.04, 0.1, 0.2, 0.35, 0.5 from 80 other starts sheared from rest
  (sampler mode ``strains``: one frame per start at each strain) and at gamma = 1, 2, 5 from 20
  starts with 4 frames each (at gamma and 0.05, 0.10, 0.15 after it), 80 graphs per strain.
* ``smoke``: a tiny grid (N = 40, a few frames) for tests of the study runner.
* Arrested conditions (issue 19 section 2; names end in ``_arrested``): the paper's grid points
  where N = 400 shear-jams, sampled as the frictional contact network of the jammed state
  (sampler mode ``arrest``, :data:`ARREST`: one frame per start at confirmed arrest, a start
  still flowing at ``max_strain = 3`` gives none).  Each start is an independent packing:
  test conditions :data:`ARRESTED_TEST_SEEDS` (80 starts), the training condition
  :data:`ARRESTED_TRAIN_SEEDS` (160 starts, split 128 / 32 by start).  They are sampled at the
  converged near-jamming step ``disp_max = 5e-4`` (:data:`NEAR_JAMMING_SIM`,
  docs/convergence.md; the flowing conditions keep 2e-3).  ``phi_sigma``: test phi = 0.80 at
  sigma/sigma0 = 50, 100 (for the phi = 0.70 training conditions, and the phi = 0.80 ones
  of the same group); ``mu_s``: test phi = 0.80 at mu_s = 0.5, 1, 10 and train at phi = 0.80,
  mu_s = 0.5 from arrested starts.  Only these, resumable, 2 processes::

      python -m fcn_gnn.studies sample phi_sigma mu_s --only '_arrested$' --workers 2

  then evaluate the committed models on them without training anything::

      python -m fcn_gnn.study phi_sigma --no-sample --no-train

  Cost measured 2026-12-17 (test_phi0.8_stress100_arrested, seeds 1000 and 1001, one core,
  load ~6.5 on 2 cores): 142 and 79 CPU-s per start, arrest at gamma 0.48 (after one slow
  episode that resumed) and 0.24; about 300 CPU-s per unit strain, so a start that flows to
  ``max_strain`` costs ~900 CPU-s.

* N = 1600 test conditions (issue 19 section 3; :data:`N_LARGE`): phi = 0.80 at
  sigma/sigma0 = 10 in ``phi_sigma`` and mu_s = 10 at phi = 0.76 in ``mu_s``, near jamming at
  N = 400 (there the criterion alone called 7 of 9 and 12 of 20 starts jammed; confirmed, 1 of
  the 9 arrests, docs/arrest.md) while N = 1600 flows (docs/convergence_n1600.md): does a model
  trained at N = 400 transfer to the larger, flowing system there?  4 starts x 5 frames,
  tested by the N = 400 models of the group; their rows carry ``n_particles`` 1600 and stand
  apart in the tables and figures.  Not sampled yet (about 1,300 CPU-s per start at phi =
  0.80).

A test condition of the strain study selects its frames from runs that hold several strains
(``Condition.select``: the listed strain and the window of frames after it).  Conditions are
:class:`fcn_gnn.conditions.Condition` values.
"""

from __future__ import annotations

import argparse
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

from joblib import Parallel, delayed

from fcn_gnn.conditions import Condition
from fcn_gnn.sample import ensure_dataset

__all__ = ["ARREST", "ARRESTED_TEST_SEEDS", "ARRESTED_TRAIN_SEEDS", "BASE_SIM", "CONVERGED",
           "N_LARGE", "NEAR_JAMMING_PHI", "NEAR_JAMMING_SIM", "STEADY", "TRAIN_SEEDS",
           "TEST_SEEDS", "Study", "STUDIES", "check_disjoint", "condition_status",
           "is_arrested", "main", "sample_conditions", "status_table"]

#: the simulator's default, converged time stepping (implicit tangential springs, the spring
#: cap on sticking rolling springs only; docs/convergence.md)
CONVERGED = dict(springs="auto", spring_dt_fraction=1.0)
#: SimConfig fields shared by every study condition (a condition overrides some of them)
BASE_SIM = dict(n_particles=400, size_ratio=1.4, stress=10.0, mu_s=0.5, mu_r=0.0,
                critical_load=1.0, contact_law="lfdem", disp_max=2e-3, **CONVERGED)
#: steady-state sampling: n_frames per start after warmup_strain, one every frame_interval
STEADY = dict(mode="steady", n_frames=20, warmup_strain=1.0, frame_interval=0.05,
              rheology_interval=0.01)
TRAIN_SEEDS = tuple(range(20))
TEST_SEEDS = tuple(range(1000, 1004))
#: arrested conditions (sampler mode ``arrest``): one frame per start, at confirmed arrest; a
#: start that has not arrested by ``max_strain`` (strain units) flowed and gives no frame
ARREST = dict(mode="arrest", n_frames=1, max_strain=3.0, rheology_interval=0.01)
#: the converged time step near jamming (docs/convergence.md): max displacement per step, in a
NEAR_JAMMING_SIM = dict(disp_max=5e-4)
#: conditions at phi >= NEAR_JAMMING_PHI are sampled at NEAR_JAMMING_SIM (issue 19 section 4:
#: docs/convergence.md finds eta_g at phi = 0.80 18-21 % low at disp_max 2e-3 and 1e-3 against
#: 2.5e-4, and within 4 % at 5e-4; 2e-3 is converged at phi = 0.76).  Until 2026-12-18 the
#: flowing phi = 0.78 and 0.80 conditions were sampled at 2e-3; their data carry other cache
#: keys now, and the jobs that trained or tested on them run again.
NEAR_JAMMING_PHI = 0.78
#: independent starts (= packing seeds) of arrested test / training conditions: disjoint from
#: TRAIN_SEEDS and from each other (check_disjoint)
ARRESTED_TEST_SEEDS = tuple(range(1000, 1080))
ARRESTED_TRAIN_SEEDS = tuple(range(2000, 2160))


@dataclass(frozen=True)
class Study:
    name: str
    #: the swept parameter(s) of the test axis (a SimConfig field, or "strain")
    param: str
    #: (group fixed fields, train overrides, test overrides): a group's training conditions are
    #: each tested on every test condition of the same group
    groups: tuple = field(default_factory=tuple)
    base: dict = field(default_factory=dict)
    train_sampling: dict = field(default_factory=lambda: dict(STEADY))
    test_sampling: dict = field(default_factory=lambda: dict(STEADY))
    train_seeds: tuple = TRAIN_SEEDS
    test_seeds: tuple = TEST_SEEDS

    def group_conditions(self) -> list[tuple[dict, list, list]]:
        """Per group: ``(fixed fields, [training Conditions], [test Conditions])``; each
        training condition of a group is tested on every test condition of the group."""
        by_name = {c.name: c for c in self.conditions()}
        out = []
        for fixed, trains, tests in self.groups:
            tr = [by_name[_name("train", {**fixed, **o})] for o in trains]
            te = [by_name[_name("test", {**fixed, **o})] for o in tests]
            out.append((dict(fixed), tr, te))
        return out

    def conditions(self, role: str | None = None) -> list[Condition]:
        """Every distinct condition of the study (train before test), each listed once."""
        out, seen = [], set()
        for fixed, trains, tests in self.groups:
            for r, lst, sampling, seeds in (("train", trains, self.train_sampling,
                                             self.train_seeds),
                                            ("test", tests, self.test_sampling, self.test_seeds)):
                if role is not None and r != role:
                    continue
                for over in lst:
                    # "_sim": SimConfig fields left out of the name (e.g. the time step)
                    sim = _sim_config({**self.base, **fixed, **over})
                    samp = {**sampling, **over.get("_sampling", {})}
                    name = _name(r, {**fixed, **over})
                    if name in seen:
                        continue
                    seen.add(name)
                    out.append(Condition(self.name, r, name, sim, samp,
                                         tuple(over.get("_seeds", seeds)),
                                         dict(over.get("_select", {}))))
        return out


def _sim_config(over: dict) -> dict:
    """The SimConfig fields of a condition: :data:`BASE_SIM`, then ``over`` (its ``"_sim"``
    entry holds fields left out of the condition's name, e.g. the time step); at
    phi >= :data:`NEAR_JAMMING_PHI` the time step is :data:`NEAR_JAMMING_SIM` unless
    ``"_sim"`` sets it."""
    sim = {**BASE_SIM, **over}
    if sim["phi"] >= NEAR_JAMMING_PHI - 1e-12:
        sim.update(NEAR_JAMMING_SIM)
    sim.update(over.get("_sim", {}))
    return {k: v for k, v in sim.items() if not k.startswith("_")}


def _name(role, over) -> str:
    if "_label" in over:
        return f"{role}_{over['_label']}"
    parts = [f"{k}{v:g}" if isinstance(v, (int, float)) else f"{k}{v}"
             for k, v in sorted(over.items()) if not k.startswith("_")]
    return f"{role}_" + "_".join(parts) + over.get("_suffix", "")


def is_arrested(sampling: dict) -> bool:
    """Sampling of arrested starts (mode ``arrest``, :data:`ARREST`)."""
    return sampling.get("mode") == "arrest"


def arrested(over: dict, seeds=ARRESTED_TEST_SEEDS) -> dict:
    """The condition ``over`` sampled from arrested starts (:data:`ARREST`) at the near-jamming
    step (:data:`NEAR_JAMMING_SIM`), from ``seeds``, named ``<name>_arrested``."""
    return {**over, "_sampling": dict(ARREST), "_sim": dict(NEAR_JAMMING_SIM),
            "_seeds": tuple(seeds), "_suffix": "_arrested"}


def check_disjoint(conditions) -> None:
    """Raise ValueError if a test condition shares a packing (same seed and packing inputs)
    with a training condition."""
    def packing(c, s):
        return (s, c.sim["n_particles"], c.sim["phi"], c.sim["size_ratio"])

    train = {packing(c, s): c.name for c in conditions if c.role == "train" for s in c.seeds}
    for c in conditions:
        if c.role != "test":
            continue
        for s in c.seeds:
            if packing(c, s) in train:
                raise ValueError(f"test condition {c.name} seed {s} shares its packing with "
                                 f"training condition {train[packing(c, s)]}: test starts must "
                                 f"be disjoint from every training start")


#: strain study, test frames: 80 starts (4 seeds x 20) sheared from rest, one frame per start
#: at each transient strain; 20 starts (4 x 5) with 4 frames per start at each steady strain
_STRAINS_TRANSIENT = dict(mode="strains", n_frames=20, strains=[0.04, 0.1, 0.2, 0.35, 0.5],
                          frames_after=0, steady_from=1.0, frame_interval=0.05,
                          rheology_interval=0.01)
_STRAINS_STEADY = dict(mode="strains", n_frames=5, strains=[1.0, 2.0, 5.0], frames_after=3,
                       steady_from=1.0, frame_interval=0.05, rheology_interval=0.01)
_PHI_TEST = [{"phi": p} for p in (0.70, 0.72, 0.74, 0.76, 0.78, 0.80)]
_MU_S_TEST = [{"mu_s": m} for m in (0.01, 0.1, 0.5, 1.0, 10.0)]

#: the paper's grid points where N = 400 shear-jams: their arrested conditions.  Not
#: sigma/sigma0 = 10: with the arrest confirmed, 8 of its 9 starts flow through gamma = 3
#: (docs/arrest.md), so its row is a flowing one (the frames of its flowing starts), and an
#: arrested condition there would cost ~900 CPU-s for every start that flows, ~18 CPU-h for
#: some 9 frames
_PHI_ARRESTED_STRESSES = (50.0, 100.0)
#: N = 1600 test conditions where N = 400 shear-jams but the larger system flows (issue 19
#: section 3; docs/convergence_n1600.md): the models trained at N = 400 tested on 4 starts x 5
#: frames = 20 graphs, 32,000 test nodes, rows with n_particles 1600
N_LARGE = 1600
_LARGE = {"n_particles": N_LARGE, "_sampling": {"n_frames": 5}}
_MU_S_ARRESTED = (0.5, 1.0, 10.0)

STUDIES = {
    "phi_sigma": Study(
        "phi_sigma", "phi", base=dict(critical_load=1.0, mu_s=0.5, mu_r=0.0),
        groups=tuple(({"stress": s}, [{"phi": 0.70}, {"phi": 0.80}],
                      _PHI_TEST + ([arrested({"phi": 0.80})] if s in _PHI_ARRESTED_STRESSES
                                   else [])
                      + ([{"phi": 0.80, **_LARGE, "_label": f"phi0.8_stress{s:g}_N{N_LARGE}"}]
                         if s == 10.0 else []))
                     for s in (10.0, 5.0, 50.0, 100.0))),
    "mu_s": Study(
        "mu_s", "mu_s", base=dict(critical_load=0.0, mu_r=0.0),
        groups=(({"phi": 0.70}, [{"mu_s": 0.01}, {"mu_s": 10.0}], _MU_S_TEST),
                ({"phi": 0.76}, [{"mu_s": 0.01}, {"mu_s": 10.0}],
                 _MU_S_TEST + [{"mu_s": 10.0, **_LARGE, "_label": f"mu_s10_phi0.76_N{N_LARGE}"}]),
                ({"phi": 0.80}, [{"mu_s": 0.01}, {"mu_s": 0.5},
                                 arrested({"mu_s": 0.5}, ARRESTED_TRAIN_SEEDS)],
                 _MU_S_TEST + [arrested({"mu_s": m}) for m in _MU_S_ARRESTED]))),
    "mu_r": Study(
        "mu_r", "mu_r", base=dict(critical_load=0.0, phi=0.70, mu_s=0.5),
        groups=(({}, [{"mu_r": 0.0}, {"mu_r": 0.01}],
                 [{"mu_r": m} for m in (0.0, 0.01, 0.05, 0.1, 0.5)]),)),
    "strain": Study(
        "strain", "strain", base=dict(critical_load=0.0, phi=0.76, mu_s=0.5, mu_r=0.0),
        train_sampling=dict(mode="transient", n_frames=20, target_strain=0.04,
                            rheology_interval=0.01),
        test_sampling=dict(_STRAINS_TRANSIENT),
        groups=(({}, [{"_sampling": {"target_strain": 0.04}, "_label": "strain0.04"},
                      {"_sampling": {"target_strain": 1.0}, "_label": "strain1"}],
                 [{"_select": {"strain": g, "window": 0.0}, "_label": f"strain{g:g}"}
                  for g in _STRAINS_TRANSIENT["strains"]]
                 + [{"_sampling": dict(_STRAINS_STEADY),
                     "_select": {"strain": g, "window": 0.05 * _STRAINS_STEADY["frames_after"]},
                     "_label": f"strain{g:g}"} for g in _STRAINS_STEADY["strains"]]),)),
    "smoke": Study(
        "smoke", "phi", base=dict(n_particles=40, critical_load=1.0, mu_s=0.5, mu_r=0.0),
        train_sampling=dict(mode="steady", n_frames=3, warmup_strain=0.05, frame_interval=0.01,
                            rheology_interval=0.01),
        test_sampling=dict(mode="steady", n_frames=2, warmup_strain=0.05, frame_interval=0.01,
                           rheology_interval=0.01),
        train_seeds=(0, 1, 2, 3), test_seeds=(1000,),
        groups=(({}, [{"phi": 0.70}, {"phi": 0.74}], [{"phi": 0.70}, {"phi": 0.74}]),)),
}


def _sample_one(cond: Condition, seed: int, cache_dir: str, on_corrupt: str = "raise") -> tuple:
    t0 = time.process_time()
    path = ensure_dataset(cond.sim_config(), cond.mode, cond.n_frames, [seed], cache_dir,
                          progress=False, on_corrupt=on_corrupt, **cond.mode_kwargs)[0]
    return cond.name, seed, str(path), time.process_time() - t0


def sample_conditions(conditions, cache_dir, workers: int = 2, log=print,
                      on_corrupt: str = "raise") -> list:
    """Sample every (condition, seed) not yet in the cache, ``workers`` processes at a time,
    in the order given (so the first conditions finish first).  Returns
    ``[(condition name, seed, path, CPU seconds)]``; cached runs cost ~0 CPU seconds.
    ``on_corrupt``: a cached file that fails its checks raises, or is sampled again
    (``"regenerate"``; :func:`fcn_gnn.sample.ensure_dataset`)."""
    jobs, seen = [], set()
    for c in conditions:  # conditions that share their data (same cache key) share the jobs
        key = c.data_key()
        for s in c.seeds:
            if (key, s) not in seen:
                seen.add((key, s))
                jobs.append((c, s))
    out = []
    gen = Parallel(n_jobs=workers, return_as="generator")(
        delayed(_sample_one)(c, s, str(cache_dir), on_corrupt) for c, s in jobs)
    for k, res in enumerate(gen, 1):
        out.append(res)
        log(f"[{k}/{len(jobs)}] {res[0]} seed {res[1]}: {res[3]:.0f} CPU-s -> {res[2]}")
    return out


def condition_status(conditions, cache_dir) -> list[dict]:
    """Per condition, what the cache holds: ``runs`` of ``of`` run files present (a run file
    appears only when its run is complete), the simulation ``cpu_s`` they record, and an
    estimate ``cpu_s_left`` for the missing ones (the mean CPU per run of the condition's runs so
    far or, before its first, of the other runs of its cache key: the same sampling from other
    seeds, e.g. the test starts of a training condition; None when the key holds none), and
    ``arrested``: how many of the starts in those files ended in a
    confirmed arrest (fcn_gnn.jobs.arrest_counts)."""
    from fcn_gnn.jobs import arrest_counts_of, condition_run_paths
    from fcn_gnn.runner import meta_cpu, run_file_cpu, run_file_meta

    out = []
    for c in conditions:
        paths = condition_run_paths(c, cache_dir)
        metas = [m for m in (run_file_meta(Path(p)) for p in paths) if m is not None]
        cpu = [meta_cpu(m) for m in metas]
        left, sim = len(paths) - len(cpu), c.sim_config()
        per_run = sum(cpu) / len(cpu) if cpu else None
        if per_run is None and paths:  # the same sampling from other seeds
            same = [x for x in (run_file_cpu(q) for q in Path(paths[0]).parent.glob("seed_*.h5"))
                    if x is not None]
            per_run = sum(same) / len(same) if same else None
        out.append({"study": c.study, "condition": c.name, "n_particles": sim.n_particles,
                    "disp_max": sim.disp_max, "runs": len(cpu), "of": len(paths),
                    "arrested": arrest_counts_of(metas)["n_arrested"],
                    "cpu_s": float(sum(cpu)),
                    "cpu_s_left": None if per_run is None else float(left * per_run)})
    return out


def status_table(rows: list[dict]) -> str:
    """:func:`condition_status` as a plain-text table with a total line per study."""
    lines = [f"{'study':10} {'condition':34} {'N':>5} {'disp_max':>8} {'runs':>9} "
             f"{'arrested':>8} {'CPU-s':>9} {'CPU-s left (est.)':>17}"]
    for r in rows:
        left = "-" if r["runs"] == r["of"] else (
            "?" if r["cpu_s_left"] is None else f"{r['cpu_s_left']:.0f}")
        lines.append(f"{r['study']:10} {r['condition']:34} {r['n_particles']:>5} "
                     f"{r['disp_max']:>8g} {r['runs']:>4}/{r['of']:<4} {r['arrested']:>8} "
                     f"{r['cpu_s']:>9.0f} {left:>17}")
    for s in dict.fromkeys(r["study"] for r in rows):
        rs = [r for r in rows if r["study"] == s]
        done = sum(r["runs"] == r["of"] for r in rs)
        unknown = sum(r["runs"] < r["of"] and r["cpu_s_left"] is None for r in rs)
        est = sum(r["cpu_s_left"] or 0.0 for r in rs if r["runs"] < r["of"])
        lines.append(f"{s}: {done} of {len(rs)} conditions complete; about {est:.0f} CPU-s "
                     "left (estimated)" + (f", {unknown} conditions without an estimate (no "
                                           "run of their sampling yet)" if unknown else ""))
    return "\n".join(lines)


def main(argv=None) -> None:
    """``python -m fcn_gnn.studies sample|list|status NAME [NAME ...] [--role R] [--only RE]``.
    NAME: a paper study, or a study beyond the paper (:mod:`fcn_gnn.beyond`; the conditions it
    reads, so that its data can be sampled ahead, ``--workers`` at a time)."""
    from fcn_gnn import beyond_specs  # imports this module

    ap = argparse.ArgumentParser(description="Sample the data of paper studies (and of the "
                                             "studies beyond the paper) into the cache")
    ap.add_argument("command", choices=["sample", "list", "status"],
                    help="sample what is missing; list the conditions; status: what the "
                         "cache holds of each (runs, CPU, an estimate of what is left)")
    ap.add_argument("studies", nargs="+", choices=sorted(STUDIES) + list(beyond_specs.STUDY_NAMES))
    ap.add_argument("--role", choices=["train", "test"], default=None)
    ap.add_argument("--only", default=None,
                    help="regular expression a condition name must match (e.g. 'stress10$')")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cache-dir", default=os.environ.get("FCN_CACHE", "data/cache"))
    a = ap.parse_args(argv)

    def conditions_of(name):  # a beyond study: the conditions it reads (sliding: noise's)
        if name in STUDIES:
            return STUDIES[name].conditions()
        return beyond_specs.sampled_conditions(beyond_specs.data_study(name))

    by_study = {name: conditions_of(name) for name in a.studies}
    for cs in by_study.values():
        check_disjoint(cs)
    conds = [c for cs in by_study.values() for c in cs
             if (a.role is None or c.role == a.role)
             and (a.only is None or re.search(a.only, c.name))]
    if a.command == "list":
        for c in conds:
            print(c.study, c.name, c.n_graphs, c.sim, c.sampling)
    elif a.command == "status":
        print(status_table(condition_status(conds, a.cache_dir)))
    else:
        sample_conditions(conds, a.cache_dir, a.workers)


if __name__ == "__main__":
    main()
