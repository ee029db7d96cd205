"""Data of the studies beyond the paper (``python -m fcn_gnn.beyond``): which conditions each
study samples, trains on and tests on, at the real scale and at smoke scale.

Kept out of :data:`fcn_gnn.studies.STUDIES` (whose entries ``python -m fcn_gnn.study`` runs and
``python -m fcn_gnn.report docs`` documents) but built from the same :class:`Study` and
:data:`~fcn_gnn.studies.BASE_SIM`, so conditions with the same sampling share the cache with
the paper studies (the noise and edge studies read the cached ``phi_sigma`` data; the future
study reads them for delta_strain = 0.05, 0.2 and samples its own condition with a frame every
0.01 of strain for delta_strain = 0.01; the size study samples N = 1600 and 6400).
"""

from __future__ import annotations

import dataclasses

from fcn_gnn.studies import STEADY, STUDIES, Study, is_arrested

__all__ = ["BEYOND_DISP_MAX", "NOISE_LEVELS", "PAIR_STUDIES", "SCALES", "STUDY_MODELS",
           "STUDY_NAMES", "data_study", "spec", "sampled_conditions"]

STUDY_NAMES = ("noise", "edges", "sliding", "future", "size")
#: the studies that read the noise study's conditions and node models
PAIR_STUDIES = ("edges", "sliding")
#: the models of each study, in table order
STUDY_MODELS = {"noise": ["deepgcn", "features_mlp", "gap_fitted", "gap_exact", "majority"],
                "edges": ["deepgcn", "features_mlp", "gap_fitted", "gap_exact", "majority"],
                "sliding": ["deepgcn", "features_mlp", "gap_fitted", "majority"],
                "future": ["deepgcn", "persistence", "rule_now", "features_mlp", "majority"],
                "size": ["deepgcn", "gap_exact", "gap_fitted", "majority"]}

#: positional noise sigma_x of the noise and edge studies (units of the small radius a)
NOISE_LEVELS = (1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2)
SCALES = ("full", "smoke")

#: delta_strain = 0.01 needs frames 0.01 apart: its own steady condition (own cache key);
#: 4 training starts x 30 frames and 2 test starts per condition (what the CPU allowed)
_STEADY_001 = dict(STEADY, n_frames=30, frame_interval=0.01)
_SMOKE_SAMPLING = dict(mode="steady", n_frames=6, warmup_strain=0.05, frame_interval=0.01,
                       rheology_interval=0.01)


#: the time step these studies were sampled and trained at, at every phi (disp_max; strain
#: units per step of the fastest particle, in units of the small radius).  phi_sigma samples
#: phi >= 0.78 at 5e-4 since 2026-12-18 (fcn_gnn.studies.NEAR_JAMMING_PHI, issue 19 section 4);
#: these studies keep the 2e-3 data they were run on, so their committed jobs stay finished:
#: their questions (noise, pair labels, sliding, the FCN a strain later) compare models on the
#: same frames, and moving them to 5e-4 is a rerun of every job (docs/beyond.md says so)
BEYOND_DISP_MAX = 2e-3


def _phi_sigma_stress(stress: float) -> tuple:
    """(training conditions, test conditions) of the phi_sigma group at ``stress``, at
    :data:`BEYOND_DISP_MAX`; the group's arrested test conditions (sampler mode ``arrest``,
    issue 19, added to phi_sigma after these studies were run) and its test conditions at
    another system size (N = 1600, issue 19 section 3) are not the beyond studies' tests."""
    (_, tr, te), = [g for g in STUDIES["phi_sigma"].group_conditions()
                    if g[0] == {"stress": stress}]

    def pinned(c):
        return dataclasses.replace(c, sim={**c.sim, "disp_max": BEYOND_DISP_MAX})

    return [pinned(c) for c in tr], [pinned(c) for c in te if not is_arrested(c.sampling)
                                     and c.sim["n_particles"] == tr[0].sim["n_particles"]]


def spec(study: str, scale: str = "full") -> dict:
    """Conditions of one study: ``{"train": {key: Condition}, "test": {key: Condition}, ...}``
    (keys are the study's own names; see each branch)."""
    if scale not in SCALES:
        raise ValueError(f"scale={scale!r} is invalid: allowed {list(SCALES)}")
    if study in ("noise", "edges"):
        if scale == "full":
            tr, te = _phi_sigma_stress(10.0)
            train = [c for c in tr if c.sim["phi"] == 0.80][0]
            # 8 draws: the issue asks for >= 2000 training graphs; the frames that flow
            # (18 of 20 starts at the converged default, 340 frames) x 5 gave 1700 in all.
            return {"train": train, "tests": te, "draws": 8, "levels": NOISE_LEVELS}
        sm = STUDIES["smoke"].group_conditions()[0]
        return {"train": sm[1][0], "tests": sm[2], "draws": 2, "levels": (1e-3, 1e-2)}
    if study == "future":
        if scale == "full":
            out = {}
            for stress in (10.0, 100.0):
                tr, te = _phi_sigma_stress(stress)
                # at sigma/sigma0 = 100 every phi = 0.80 start shear-jams at N = 400 under
                # converged steps (docs/convergence.md), leaving nothing to train on: train on
                # phi_sigma's other training phi, 0.70, and test at 0.76 (and 0.80, jammed)
                phi_tr = 0.80 if stress == 10.0 else 0.70
                train = [c for c in tr if c.sim["phi"] == phi_tr][0]
                pin = {"disp_max": BEYOND_DISP_MAX}
                s01 = Study("future001", "phi", base=dict(critical_load=1.0, mu_s=0.5,
                                                          mu_r=0.0),
                            train_sampling=dict(_STEADY_001), test_sampling=dict(_STEADY_001),
                            train_seeds=tuple(range(4)), test_seeds=(1000, 1001),
                            groups=(({"stress": stress},
                                     [{"phi": phi_tr, "_sim": pin,
                                       "_label": f"phi{phi_tr:g}_stress{stress:g}_every0.01"}],
                                     [{"phi": p, "_sim": pin,
                                       "_label": f"phi{p:g}_stress{stress:g}_every0.01"}
                                      for p in (0.76, 0.80)]),))
                (_, tr01, te01), = s01.group_conditions()
                out[stress] = {
                    0.05: (train, [c for c in te if c.sim["phi"] in (0.76, 0.80)], 1),
                    0.2: (train, [c for c in te if c.sim["phi"] in (0.76, 0.80)], 4),
                    0.01: (tr01[0], te01, 1)}
            return {"by_stress": out}
        sm = Study("future_smoke", "phi", base=dict(n_particles=40, critical_load=1.0,
                                                    mu_s=0.5, mu_r=0.0),
                   train_sampling=dict(_SMOKE_SAMPLING), test_sampling=dict(_SMOKE_SAMPLING),
                   train_seeds=(0, 1, 2), test_seeds=(1000,),
                   groups=(({"stress": 10.0}, [{"phi": 0.74}], [{"phi": 0.74}]),))
        (_, tr, te), = sm.group_conditions()
        return {"by_stress": {10.0: {0.01: (tr[0], te, 1), 0.02: (tr[0], te, 2)}}}
    if study == "size":
        if scale == "full":
            tr, te = _phi_sigma_stress(10.0)
            n400 = [c for c in te if c.sim["phi"] == 0.70][0]
            big = Study("size", "n_particles", base=dict(critical_load=1.0, mu_s=0.5, mu_r=0.0,
                                                         stress=10.0, phi=0.70),
                        test_seeds=(1000, 1001),
                        groups=(({}, [], [{"n_particles": 1600,
                                           "_sampling": {"n_frames": 10}},
                                          {"n_particles": 6400,
                                           "_sampling": {"n_frames": 4}}]),))
            tests = [n400, *[c for c in big.conditions("test")]]
            return {"models": ["results/phi_sigma/models/train_phi0.7_stress10__paper",
                               "results/phi_sigma/models/train_phi0.7_stress10__engineered"],
                    "train": [c for c in tr if c.sim["phi"] == 0.70][0], "tests": tests}
        sm = STUDIES["smoke"].group_conditions()[0]
        big = Study("size_smoke", "n_particles", base=dict(critical_load=1.0, mu_s=0.5,
                                                           mu_r=0.0, phi=0.70),
                    train_sampling=dict(_SMOKE_SAMPLING), test_sampling=dict(_SMOKE_SAMPLING,
                                                                             n_frames=2),
                    test_seeds=(1000,),
                    groups=(({}, [], [{"n_particles": 80}]),))
        return {"models": None, "train": sm[1][0], "tests": [sm[2][0],
                                                             *big.conditions("test")]}
    raise ValueError(f"study={study!r} is invalid: allowed ['noise', 'edges', 'future', 'size']")


def data_study(study: str) -> str:
    """The study whose conditions ``study`` reads (the pair studies read the noise study's)."""
    return "noise" if study in PAIR_STUDIES else study


def sampled_conditions(study: str, scale: str = "full") -> list:
    """Every condition a study reads (training first)."""
    s = spec(study, scale)
    if study in ("noise", "edges", "size"):
        return [s["train"], *s["tests"]]
    out = []
    for by_d in s["by_stress"].values():
        for tr, te, _ in by_d.values():
            for c in (tr, *te):
                if c not in out:
                    out.append(c)
    return out
