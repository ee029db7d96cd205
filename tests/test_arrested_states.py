"""The FCN of a shear-jammed state (issue 19 section 2) and the per-start arrest record of every
sampler mode (section 1, study level): smoke scale, N = 40."""

import json
from pathlib import Path

import numpy as np
import pytest

import fcn_gnn.jobs as jobs
from fcn_env import SimConfig, Simulator
from fcn_gnn.io import read_run
from fcn_gnn.sample import ensure_dataset, sample_run, sampling_key

ROOT = Path(__file__).resolve().parents[1]

# tests/test_arrest.py's arresting case: dense, very frictional, tiny: arrests at gamma ~ 0.017
ARRESTS = dict(n_particles=40, phi=0.83, stress=1000.0, mu_s=10.0, mu_r=10.0, jam_strain=1e-3,
               seed=0)
# a dilute-ish start that flows through the whole max_strain
FLOWS = dict(n_particles=40, phi=0.70, stress=10.0, seed=0)
ARREST_KW = dict(max_strain=0.1, rheology_interval=0.01)


def _shear_to_arrest(cfg, dg=0.01, max_strain=0.1):
    """Independently of the sampler: the same increments until confirmed arrest."""
    sim = Simulator(cfg)
    while sim.state.strain < max_strain - 1e-12 and not sim.jammed:
        sim.advance(strain=dg)
    return sim


def test_arrest_mode_writes_one_frame_at_confirmed_arrest_labelled_as_observed():
    cfg = SimConfig(**ARRESTS)
    run = sample_run(cfg, "arrest", 1, progress=False, **ARREST_KW)
    meta = run.attrs["meta"]
    (f,) = run.frames
    (rec,) = meta["arrest_starts"]
    assert rec["state"] == "arrested" and meta["jammed"]
    assert rec["strain_at_arrest"] < 0.05 and rec["packing_seed"] == 0
    assert rec["n_resumed_episodes"] == 0 and rec["resumed_episodes"] == []
    sim = _shear_to_arrest(cfg)
    assert sim.jammed
    o = sim.observe()
    assert f.strain == pytest.approx(sim.state.strain, abs=1e-12)
    np.testing.assert_array_equal(f.node_labels, np.asarray(o.node_labels))
    np.testing.assert_array_equal(f.contact_states, np.asarray(o.contact_states))
    np.testing.assert_allclose(f.positions, sim.state.positions, rtol=0, atol=1e-12)
    assert f.packing_seed == 0
    # the network holds: the frame has frictional (sticking) contacts
    assert np.count_nonzero(f.contact_states == 2) > 0


def test_arrested_state_is_static_so_waiting_gains_nothing():
    sim = _shear_to_arrest(SimConfig(**ARRESTS))
    assert sim.jammed
    o0, x0 = sim.observe(), np.array(sim.state.positions)
    g0 = float(sim.state.strain)
    # several more criterion windows under the same stress (the arrest does not stop it)
    t_window = ARRESTS["jam_strain"] / (sim.config.jam_rate * ARRESTS["stress"])
    sim.advance(time=5 * t_window, stop_on_jam=False)
    o1 = sim.observe()
    assert sim.jammed and sim.arrest.episodes == []
    assert abs(float(sim.state.strain) - g0) < 1e-6
    box = np.asarray(sim.state.box)
    d = np.asarray(sim.state.positions) - x0
    d -= np.round(d / box) * box  # periodic images
    assert np.abs(d).max() < 1e-6  # in units of a
    np.testing.assert_array_equal(np.asarray(o1.node_labels), np.asarray(o0.node_labels))


def test_flowing_start_writes_no_frame_and_is_recorded_flowing(tmp_path):
    cfg = SimConfig(**FLOWS)
    kw = dict(max_strain=0.02, rheology_interval=0.01)
    (path,) = ensure_dataset(cfg, "arrest", 1, [3], tmp_path, progress=False, **kw)
    run = read_run(path)
    (rec,) = run.attrs["meta"]["arrest_starts"]
    assert run.frames == [] and rec["state"] == "flowing" and rec["strain_at_arrest"] is None
    assert rec["strain_end"] == pytest.approx(0.02) and rec["packing_seed"] == 3
    assert not run.attrs["meta"]["jammed"]
    assert len(run.rheology["strain"]) == 2
    # the cached file is reused (the same key), and the mode has its own key
    assert ensure_dataset(cfg, "arrest", 1, [3], tmp_path, progress=False, **kw) == [path]
    assert sampling_key(cfg, "arrest", 1, **kw) != sampling_key(
        cfg, "arrest", 1, max_strain=0.03, rheology_interval=0.01)


def test_arrest_mode_values_are_refused_by_name():
    cfg = SimConfig(**FLOWS)
    with pytest.raises(ValueError, match="n_frames=2 is invalid for mode='arrest'"):
        sample_run(cfg, "arrest", 2, progress=False, **ARREST_KW)
    with pytest.raises(ValueError, match="max_strain=0.015 must be a whole multiple"):
        sample_run(cfg, "arrest", 1, progress=False, max_strain=0.015, rheology_interval=0.01)
    with pytest.raises(ValueError, match="max_strain=-1"):
        sample_run(cfg, "arrest", 1, progress=False, max_strain=-1.0)


def test_arrest_run_resumes_identically(tmp_path, monkeypatch):
    """Interrupted after its first checkpoint, the run resumes from the simulator checkpoint
    and writes the same frame and record as an uninterrupted run."""
    import fcn_gnn.sample.record as smp

    cfg = SimConfig(**ARRESTS)
    ref = sample_run(cfg, "arrest", 1, progress=False, **ARREST_KW)
    real = smp.advance_and_record
    calls = {"n": 0}

    def crash_after_checkpoint(*a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(smp, "advance_and_record", crash_after_checkpoint)
    with pytest.raises(KeyboardInterrupt):
        ensure_dataset(cfg, "arrest", 1, [0], tmp_path, progress=False, checkpoint_seconds=0.0,
                       **ARREST_KW)
    key_dir = tmp_path / sampling_key(cfg, "arrest", 1, **ARREST_KW)
    assert (key_dir / "seed_0.h5.simckpt").exists()
    monkeypatch.setattr(smp, "advance_and_record", real)
    (path,) = ensure_dataset(cfg, "arrest", 1, [0], tmp_path, progress=False, **ARREST_KW)
    run = read_run(path)
    np.testing.assert_array_equal(run.frames[0].positions, ref.frames[0].positions)
    np.testing.assert_array_equal(run.frames[0].node_labels, ref.frames[0].node_labels)
    assert run.attrs["meta"]["arrest_starts"] == ref.attrs["meta"]["arrest_starts"]


@pytest.mark.parametrize("mode,kw", [
    ("steady", dict(warmup_strain=0.01, frame_interval=0.01, rheology_interval=0.01)),
    ("transient", dict(target_strain=0.02, rheology_interval=0.01)),
    ("strains", dict(strains=[0.01, 0.02], rheology_interval=0.01)),
    ("episode", dict(warmup_strain=0.01, frame_interval=0.01, rheology_interval=0.01)),
])
def test_every_mode_records_each_starts_arrest_state(mode, kw):
    run = sample_run(SimConfig(**ARRESTS), mode, 2, progress=False, **kw)
    recs = run.attrs["meta"]["arrest_starts"]
    per_run = mode in ("steady", "episode")
    assert len(recs) == (1 if per_run else 2)
    assert [r["start"] for r in recs] == list(range(len(recs)))
    for r in recs:
        assert r["state"] in ("flowing", "candidate", "arrested")
        assert set(r) == {"start", "packing_seed", "state", "strain_at_arrest", "strain_end",
                          "n_resumed_episodes", "resumed_episodes"}
        assert (r["strain_at_arrest"] is None) == (r["state"] != "arrested")
        assert r["n_resumed_episodes"] == len(r["resumed_episodes"])


# ---------------------------------------------------------------------------- study level
FAST = ["trainer.max_epochs=2", "trainer.patience=100", "model.hidden=8"]
_ARR_SIM = {k: v for k, v in ARRESTS.items() if k not in ("n_particles", "phi", "seed")}


def _mini_study():
    """The smoke grid's phi = 0.70 training condition tested on two flowing conditions (two
    starts each) and on an arrested one (three starts of tests/test_arrest.py's case)."""
    from fcn_gnn.studies import STUDIES, Study

    smoke = STUDIES["smoke"]
    arrested = {"phi": 0.83, "_sim": _ARR_SIM, "_seeds": (1000, 1002, 1005),
                "_sampling": dict(mode="arrest", n_frames=1, max_strain=0.1,
                                  rheology_interval=0.01), "_suffix": "_arrested"}
    return Study("arrest_smoke", "phi", base=smoke.base, train_sampling=smoke.train_sampling,
                 test_sampling=smoke.test_sampling, train_seeds=smoke.train_seeds,
                 test_seeds=(1000, 1001),
                 groups=(({}, [{"phi": 0.70}], [{"phi": 0.70}, {"phi": 0.74}, arrested]),))


def _mark_arrested(path):
    """Rewrite a cached steady run as if its start had arrested after its frames."""
    from fcn_gnn.io import write_run

    run = read_run(path)
    meta = dict(run.attrs["meta"], jammed=True, jammed_at_strain=0.08)
    meta["arrest_starts"] = [dict(meta["arrest_starts"][0], state="arrested",
                                  strain_at_arrest=0.08)]
    write_run(path, run.config, run.frames, run.rheology, meta, complete=True)


@pytest.fixture(scope="module")
def arrest_study(tmp_path_factory):
    import fcn_gnn.study as study_mod
    from fcn_gnn.studies import STUDIES

    cache = tmp_path_factory.mktemp("arrest_cache")
    results = tmp_path_factory.mktemp("arrest_results")
    study = _mini_study()
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(STUDIES, study.name, study)
        by = {c.name: c for c in study.conditions()}
        # test_phi0.7: one of its two starts arrested; test_phi0.74: both
        mark = [jobs.condition_paths(by["test_phi0.7"], cache, True)[1],
                *jobs.condition_paths(by["test_phi0.74"], cache, True)]
        for p in mark:
            _mark_arrested(p)
        res = study_mod.run_study(study.name, results, cache, jobs=1, inputs=["paper"],
                                  overrides=FAST, console=False)
        yield study, results / study.name, cache, res, mp


def _rows_of(rows, test_name, study):
    c = next(c for c in study.conditions() if c.name == test_name)
    state = "arrested" if c.arrested else "flowing"
    return [r for r in rows if r["test"] == c.params("phi") and r["state"] == state]


def test_condition_with_a_flowing_start_keeps_its_frames_and_is_not_jammed(arrest_study):
    study, out, _, res, _ = arrest_study
    rows = _rows_of(res["rows"], "test_phi0.7", study)
    assert len(rows) == 4  # deepgcn + 3 baselines
    for r in rows:
        # rule 1 called it jammed (half its starts) and dropped its frames
        assert r["jammed"] is False and r["accuracy"] is not None
        assert r["n_graphs"] == 4 and r["n_starts"] == 2  # both starts' frames are scored
        assert (r["state"], r["n_arrested"], r["n_resumed_episodes"]) == ("flowing", 1, 0)
    rheo = json.loads((out / "rheology.json").read_text())
    assert rheo["test_phi0.7"]["n_arrested"] == 1 and rheo["test_phi0.7"]["starts"] == 2
    assert rheo["test_phi0.7"]["strain_at_arrest"] == [0.08]


def test_all_arrested_is_jammed_and_the_arrested_condition_has_scores(arrest_study):
    study, out, _, res, _ = arrest_study
    for r in _rows_of(res["rows"], "test_phi0.74", study):
        assert r["jammed"] is True and r["accuracy"] is None and r["n_arrested"] == 2
    arr = _rows_of(res["rows"], "test_phi0.83_arrested", study)
    assert {r["model"] for r in arr} == {"deepgcn", "gap_exact", "gap_fitted", "majority"}
    for r in arr:
        assert r["state"] == "arrested" and r["jammed"] is True
        assert r["n_arrested"] == 3 and r["n_graphs"] == 3 and r["n_starts"] == 3
        assert 0.0 <= r["accuracy"] <= 1.0 and r["accuracy_ci"] is not None
    # the exact CLM rule reproduces the labels of the arrested network too
    assert next(r for r in arr if r["model"] == "gap_exact")["accuracy"] == 1.0
    rheo = json.loads((out / "rheology.json").read_text())["test_phi0.83_arrested"]
    assert rheo["state"] == "arrested" and rheo["n_arrested"] == 3 and rheo["eta_r"] is None
    assert rheo["Z_mu"] > 0  # the frictional network of the jammed state
    assert all(0 < g < 0.1 for g in rheo["strain_at_arrest"])
    md = (out / "summary.md").read_text()
    assert "shear-jammed" in md and "(arrested: 3 starts)" in md
    summary = json.loads((out / "summary.json").read_text())
    assert {r["state"] for r in summary} == {"flowing", "arrested"}


def test_studies_doc_states_each_arrested_condition_with_its_score(arrest_study):
    """docs/studies.md's near-jamming statement lists every scored arrested condition: its
    arrest count out of its starts, the strain at arrest, Z_mu, and the DeepGCN's score with
    the interval over starts, as they stand in rheology.json and summary.json."""
    from fcn_gnn.report import arrested_markdown

    study, out, _, _, _ = arrest_study
    md = arrested_markdown(out.parent, {study.name: study})
    rheo = json.loads((out / "rheology.json").read_text())["test_phi0.83_arrested"]
    row = next(r for r in json.loads((out / "summary.json").read_text())
               if r["state"] == "arrested" and r["model"] == "deepgcn")
    line, = [x for x in md.splitlines() if x.startswith("* ")]
    assert "(test_phi0.83_arrested): 3 of 3 independent starts arrest" in line
    assert f"Z_μ at arrest {rheo['Z_mu']:.2f}" in line
    lo, hi = row["accuracy_ci"]
    assert "DeepGCN (paper inputs): train phi = 0.7, stress = 10," in line
    # 3 starts: the interval is marked as one over too few starts (fcn_gnn.report.FEW_STARTS)
    assert row["n_starts"] == 3
    assert line.endswith(f": {row['accuracy']:.4f} [{lo:.4f}, {hi:.4f}]‡.")
    assert arrested_markdown(out.parent / "nowhere", {study.name: study}) == ""


def test_studies_doc_names_the_grid_points_that_have_no_numbers_yet(arrest_study):
    """docs/studies.md lists, per study, the training conditions without a model and the test
    conditions no model has scored; a flowing test condition whose every start arrested is a
    result (its jammed row), not pending; an untrainable training condition is not pending."""
    from fcn_gnn.report import pending_markdown

    study, out, _, _, _ = arrest_study
    rows = json.loads((out / "summary.json").read_text())
    assert pending_markdown(study, rows, {}) == ""  # every grid point of the mini study scored
    arrested = [r for r in rows if r["state"] == "arrested"]
    md = pending_markdown(study, [r for r in rows if r not in arrested], {})
    assert "test conditions no model has scored yet: `test_phi0.83_arrested`" in md
    assert "training conditions" not in md and "test_phi0.74`" not in md
    assert f"python -m fcn_gnn.studies sample {study.name} --only '^NAME$'" in md
    md = pending_markdown(study, [], {})
    assert "training conditions with no model yet: `train_phi0.7`" in md
    assert "`test_phi0.7`, `test_phi0.74`, `test_phi0.83_arrested`" in md
    unt = {"sittings": [{"untrainable": [{"train": "train_phi0.7"}]}]}
    assert "training conditions" not in pending_markdown(study, [], unt)


def test_accuracy_figure_marks_arrested_points_with_their_own_marker(arrest_study):
    from fcn_gnn.plots import ARRESTED_MARKERS, _accuracy_figure

    _, _, _, res, _ = arrest_study
    fig = _accuracy_figure(res["rows"], "phi", [("all", {})])
    lines = fig.axes[0].get_lines()
    arr = [ln for ln in lines if ln.get_gid() == "arrested"]
    assert {ln.get_marker() for ln in arr} == set(ARRESTED_MARKERS.values())
    assert all(list(ln.get_xdata()) == [0.83] for ln in arr)
    # the flowing lines do not run through the arrested point
    assert all(0.83 not in list(ln.get_xdata()) for ln in lines if ln.get_gid() != "arrested")


def test_rheology_figure_draws_arrested_conditions_off_the_flowing_lines(arrest_study):
    from matplotlib.figure import Figure

    import fcn_gnn.plots as plots

    _, out, _, _, _ = arrest_study
    rheo = json.loads((out / "rheology.json").read_text())
    figs = []
    real = Figure.savefig
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Figure, "savefig", lambda self, *a, **k: (figs.append(self),
                                                             real(self, *a, **k)))
        plots.study_rheology(rheo, "phi", [("all", {})], out / "rheo_test.png")
    zmu = figs[0].axes[2].get_lines()
    (star,) = [ln for ln in zmu if ln.get_gid() == "arrested"]
    assert list(star.get_xdata()) == [0.83] and star.get_marker() == "*"
    flowing = [ln for ln in zmu if ln.get_gid() != "arrested" and len(ln.get_xdata())]
    assert flowing and all(0.83 not in list(ln.get_xdata()) for ln in flowing)


def test_old_rule_rows_are_recomputed_without_retraining(arrest_study, monkeypatch):
    import fcn_gnn.fit as fit_mod
    import fcn_gnn.study as study_mod
    from fcn_common.fileio import sha256_file

    study, out, cache, res, _ = arrest_study
    key = "train_phi0.7__paper"
    rows_path, model_dir = out / "rows" / f"{key}.json", out / "models" / key
    weights_file = model_dir / json.loads((model_dir / "model.json").read_text())["weights"]["file"]
    weights = sha256_file(weights_file)
    model_json = sha256_file(model_dir / "model.json")
    rec = json.loads(rows_path.read_text())
    assert rec["rule_version"] == jobs.RULE_VERSION
    # as rule 1 wrote it: no rule version, test_phi0.7 jammed without scores
    old = dict(rec, rows=[dict(r, jammed=True, accuracy=None) if r["test"]["phi"] == 0.7
                          else r for r in rec["rows"]])
    old.pop("rule_version")
    rows_path.write_text(json.dumps(old))
    tests = [c.name for c in study.conditions("test")]
    assert not jobs.job_done(rows_path, model_dir, tests)
    # a rule-1 record without any jammed condition stays finished
    clean = dict(rec, rows=[dict(r, jammed=False) for r in rec["rows"]])
    clean.pop("rule_version")
    (out / "clean.json").write_text(json.dumps(clean))
    assert jobs.job_done(out / "clean.json", model_dir, tests)

    def no_training(*a, **k):
        raise AssertionError("retrained a complete model")

    monkeypatch.setattr(fit_mod, "fit", no_training)
    res2 = study_mod.run_study(study.name, out.parent, cache, jobs=1, inputs=["paper"],
                               overrides=FAST, console=False, train=False)
    assert res2["ran_jobs"] == [key]
    new = json.loads(rows_path.read_text())
    assert new["rule_version"] == jobs.RULE_VERSION
    # the reloaded model keeps what the sitting that trained it recorded: its fit and the
    # training seconds (cost.json sums them), not the reload's
    assert "reloaded" not in rec["fit"] and new["fit"] == {**rec["fit"], "reloaded": True}
    assert new["cost"]["training"] == rec["cost"]["training"]
    assert new["rows"] == rec["rows"]  # the same model scores the same
    assert sha256_file(model_dir / "model.json") == model_json
    assert sha256_file(weights_file) == weights
    # now finished: a third sitting skips it
    res3 = study_mod.run_study(study.name, out.parent, cache, jobs=1, inputs=["paper"],
                               overrides=FAST, console=False, train=False)
    assert res3["skipped_jobs"] == [key] and res3["ran_jobs"] == []


def test_rows_with_intervals_over_graphs_are_scored_again_without_retraining(arrest_study,
                                                                             monkeypatch):
    """Issue 19 section 5: a record scored when intervals resampled graphs (``ci_over:
    "graphs"``) is not finished; the next sitting scores it again from the same model, and its
    rows then resample starts.  Rows without metrics (a jammed condition) do not count."""
    import fcn_gnn.fit as fit_mod
    import fcn_gnn.study as study_mod
    from fcn_common.fileio import sha256_file

    study, out, cache, _, _ = arrest_study
    key = "train_phi0.7__paper"
    rows_path, model_dir = out / "rows" / f"{key}.json", out / "models" / key
    rec = json.loads(rows_path.read_text())
    tests = [c.name for c in study.conditions("test")]
    assert jobs.job_done(rows_path, model_dir, tests)
    scored = [r for r in rec["rows"] if r["accuracy"] is not None]
    assert scored and all(r["ci_over"] == "starts" for r in scored)
    unscored = [dict(r, ci_over=None) for r in rec["rows"] if r["accuracy"] is None]
    assert not jobs.intervals_over_graphs({"rows": [*scored, *unscored]})
    old = dict(rec, rows=[dict(r, ci_over="graphs") if r["accuracy"] is not None else r
                          for r in rec["rows"]])
    rows_path.write_text(json.dumps(old))
    assert jobs.intervals_over_graphs(old) and not jobs.job_done(rows_path, model_dir, tests)
    model_json = sha256_file(model_dir / "model.json")

    def no_training(*a, **k):
        raise AssertionError("retrained a complete model")

    monkeypatch.setattr(fit_mod, "fit", no_training)
    res = study_mod.run_study(study.name, out.parent, cache, jobs=1, inputs=["paper"],
                              overrides=FAST, console=False)
    assert res["ran_jobs"] == [key]
    new = json.loads(rows_path.read_text())
    assert new["rows"] == rec["rows"] and new["fit"] == {**rec["fit"], "reloaded": True}
    assert new["cost"]["training"] == rec["cost"]["training"]
    cost = json.loads((out / "cost.json").read_text())
    assert cost["jobs"][key]["training"] == rec["cost"]["training"]
    assert sha256_file(model_dir / "model.json") == model_json
    assert jobs.job_done(rows_path, model_dir, tests)


def test_paper_grid_samples_near_jamming_at_the_converged_step():
    """Issue 19 section 4: every condition of the paper grid at phi >= 0.78 is sampled at the
    near-jamming step (disp_max 5e-4), every one below at the default 2e-3; the arrested
    conditions are the paper's shear-jamming grid points except sigma/sigma0 = 10, where the
    confirmed count says the sample flows."""
    from fcn_gnn.studies import STUDIES

    seen = 0
    for name in ("phi_sigma", "mu_s", "mu_r", "strain"):
        for c in STUDIES[name].conditions():
            want = 5e-4 if c.sim["phi"] >= 0.78 else 2e-3
            assert c.sim["disp_max"] == want, (name, c.name, c.sim["disp_max"])
            seen += c.sim["phi"] >= 0.78
    assert seen >= 20
    arrested = {c.name for c in STUDIES["phi_sigma"].conditions() if c.name.endswith("_arrested")}
    assert arrested == {"test_phi0.8_stress50_arrested", "test_phi0.8_stress100_arrested"}


def test_large_system_test_conditions_are_in_the_grid_and_apart_in_tables_and_figures():
    """Issue 19 section 3: phi = 0.80, sigma/sigma0 = 10 and mu_s = 10 at phi = 0.76 at
    N = 1600, >= 32,000 test nodes from >= 4 starts, tested by the N = 400 models of their
    group; their rows (n_particles 1600) get their own table line and their own markers, off
    the N = 400 lines."""
    from fcn_gnn.plots import LARGE_N_MARKER, _accuracy_figure
    from fcn_gnn.report import summary_markdown
    from fcn_gnn.studies import STUDIES

    for study, fixed, name in (("phi_sigma", {"stress": 10.0}, "test_phi0.8_stress10_N1600"),
                               ("mu_s", {"phi": 0.76}, "test_mu_s10_phi0.76_N1600")):
        (_, trains, tests), = [g for g in STUDIES[study].group_conditions() if g[0] == fixed]
        c = next(t for t in tests if t.name == name)
        assert c.sim["n_particles"] == 1600 and len(c.seeds) >= 4
        assert c.n_graphs * 1600 >= 32000
        assert all(t.sim["n_particles"] == 400 for t in trains)
    tr = {"phi": 0.7, "stress": 10.0, "mu_s": 0.5, "mu_r": 0.0}
    rows = []
    for n, acc in ((400, 0.9990), (1600, 0.9970)):
        for phi in (0.76, 0.80):
            for m in ("deepgcn", "gap_exact", "gap_fitted", "majority"):
                rows.append({"train": tr, "test": {**tr, "phi": phi}, "inputs": "paper",
                             "model": m, "accuracy": acc, "accuracy_ci": [acc - 1e-4, acc],
                             "ci_over": "starts", "mcc": 0.99, "prevalence": 0.7,
                             "n_graphs": 20, "n_particles": n, "jammed": False,
                             "state": "flowing"})
    rows = [r for r in rows if r["n_particles"] == 400 or r["test"]["phi"] == 0.80]
    md = summary_markdown(rows, "phi")
    assert md.count("| phi=0.7 | phi=0.8, N=1600 |") == 1 and md.count("| phi=0.7 | phi=0.8 |") == 1
    # the training parameters at N = 1600 are other starts at another size, not the training
    # condition
    same = [{**r, "test": dict(tr)} for r in rows if r["n_particles"] == 1600]
    md_same = summary_markdown(rows + same, "phi")
    assert md_same.count("| phi=0.7 | same parameters, N=1600 |") == 1
    assert "(training condition), N=1600" not in md_same
    fig = _accuracy_figure(rows, "phi", [("stress10", {"stress": 10.0})])
    ax = fig.axes[0]
    large = [ln for ln in ax.get_lines() if ln.get_gid() == "large_n"]
    assert large and all(ln.get_marker() == LARGE_N_MARKER for ln in large)
    assert {tuple(ln.get_xdata()) for ln in large} == {(0.8,)}
    lines = [ln for ln in ax.get_lines() if ln.get_gid() is None and len(set(ln.get_xdata())) > 1]
    # the N = 400 curves hold phi 0.76 and 0.80 at 0.9990 only, not the N = 1600 score
    assert lines and all(set(ln.get_ydata()) == {0.9990} for ln in lines)


def test_rheology_figure_draws_large_system_entries_off_the_lines(tmp_path):
    """A rheology entry at N = 1600 (``n_particles``) is drawn as its own marker, not joined
    to (or replacing) the N = 400 point at the same phi."""
    from matplotlib.image import imread

    import fcn_gnn.plots as plots

    def entry(phi, n, eta):
        return {"role": "test", "params": {"phi": phi, "stress": 10.0, "mu_s": 0.5,
                                           "mu_r": 0.0},
                "n_particles": n, "jammed": False, "n_starts": 4, "eta_r": eta,
                "eta_r_err": 1.0, "Z": 3.0, "Z_err": 0.1, "Z_mu": 2.5, "Z_mu_err": 0.1}

    rheo = {"a": entry(0.76, 400, 300.0), "b": entry(0.80, 400, 1600.0),
            "c": entry(0.80, 1600, 1333.0)}
    drawn = {}
    real = plots.Figure.savefig

    def keep(fig, path, **kw):
        drawn["fig"] = fig
        return real(fig, path, **kw)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(plots.Figure, "savefig", keep)
        path = plots.study_rheology(rheo, "phi", [("stress10", {"stress": 10.0})],
                                    tmp_path / "r.png")
    assert imread(path).size > 0
    ax = drawn["fig"].axes[0]
    large = [c for c in ax.containers if c.lines[0].get_gid() == "large_n"]
    assert len(large) == 1 and tuple(large[0].lines[0].get_ydata()) == (1333.0,)
    flowing = [c for c in ax.containers if c.lines[0].get_gid() != "large_n"]
    assert [tuple(c.lines[0].get_ydata()) for c in flowing] == [(300.0, 1600.0)]


def test_studies_doc_lists_arrested_scores_that_no_study_row_holds_yet(arrest_study, tmp_path):
    """docs/studies.md names the arrested conditions scored only by score_arrested.py, and
    leaves out one whose data (cache key) a study already scores as an arrested row."""
    from fcn_gnn.report import outside_arrested_markdown, study_rows_by_key

    study, out, _, _, _ = arrest_study
    scored = study_rows_by_key(out.parent, {study.name: study})
    assert scored, "the mini study scores its arrested condition"
    bench = tmp_path / "bench"
    bench.mkdir()

    def score_file(name, key):
        (bench / name).write_text(json.dumps({
            "cache_key": key, "n_frames": 80, "n_starts_flowed": 0,
            "sampling": {"config": {"phi": 0.8, "stress": 10.0, "mu_s": 1.0, "n_particles": 400}},
            "strain_at_arrest": {"median": 0.09, "min": 0.03, "max": 0.25}, "fcn_fraction": 0.868,
            "models": {"results/x/models/m__paper": {"accuracy": 0.99371875,
                                                     "accuracy_ci_low": 0.9925,
                                                     "accuracy_ci_high": 0.9949}}}))

    score_file("arrested_scores_new.json", "not_a_study_key")
    score_file("arrested_scores_old.json", next(iter(scored)))
    text = outside_arrested_markdown(bench, out.parent, {study.name: study})
    assert "m__paper 0.9937 [0.9925, 0.9949]" in text and "μs = 1, N = 400: 80 starts" in text
    assert "arrested_scores_new.json" in text and "arrested_scores_old.json" not in text
    (bench / "arrested_scores_new.json").unlink()
    assert outside_arrested_markdown(bench, out.parent, {study.name: study}) == ""


def test_a_model_trained_on_other_graphs_is_trained_afresh(arrest_study, tmp_path):
    """A complete model folder whose recorded training set (``meta.n_train_graphs``) differs
    from what its training condition gives now is dropped (or, with --no-train, refused by
    name): same cache key, frames an older jammed rule dropped."""
    import shutil

    from fcn_gnn import study_job

    study, out, _, _, _ = arrest_study
    key = "train_phi0.7__paper"
    model_dir = tmp_path / "models" / key
    shutil.copytree(out / "models" / key, model_dir)
    n = jobs.trained_on(model_dir)
    assert n is not None and n > 0
    job = {"study": study.name, "key": key, "model_dir": str(model_dir),
           "run_dir": str(tmp_path / "runs" / key), "no_train": False,
           "rows_path": str(tmp_path / "no_rows.json"), "train": study.conditions("train")[0]}

    def drop(job, n_train):  # the same config and data key: only the graph count differs
        study_job._drop_stale(job, "hash", "hash", "key", n_train)

    drop(job, n)  # the same graphs: kept
    assert (model_dir / "model.json").is_file()
    with pytest.raises(jobs.StudyError, match=rf"trained on {n} graphs .* now gives {n + 5}"):
        drop({**job, "no_train": True}, n + 5)
    assert (model_dir / "model.json").is_file()
    # the finished job's rows name the model's graphs; rows naming more make it unfinished
    rec = json.loads((out / "rows" / f"{key}.json").read_text())
    tests = [c.name for c in study.conditions("test")]
    (tmp_path / "rows.json").write_text(json.dumps(rec))
    assert jobs.job_done(tmp_path / "rows.json", model_dir, tests)
    more = dict(rec, rows=[dict(r, n_train_graphs=n + 5) for r in rec["rows"]])
    (tmp_path / "rows.json").write_text(json.dumps(more))
    assert not jobs.job_done(tmp_path / "rows.json", model_dir, tests)
    drop(job, n + 5)
    assert not model_dir.exists()


def test_arrested_learning_curve_trains_on_nested_starts_and_resumes(arrest_study, tmp_path,
                                                                    monkeypatch, load_script):
    """scripts/results/arrested_learning_curve.py on the mini study's arrested condition (three
    starts, one frame each at arrest): one start held out, a model trained on the other two and
    scored on the held-out start and on another pool; a second call trains nothing (resumes),
    and a call with another split is refused by name."""
    from fcn_gnn.studies import STUDIES

    study, _, cache, _, _ = arrest_study
    monkeypatch.setitem(STUDIES, study.name, study)
    arr = next(c for c in study.conditions() if c.arrested)
    pool = jobs.condition_paths(arr, cache, True)[0].parent
    lc = load_script("results/arrested_learning_curve")
    out = tmp_path / "curve.json"
    argv = [str(pool), "--other", str(pool), "--sizes", "2", "--test-starts", "1",
            "--model-seeds", "0", "--work-dir", str(tmp_path / "runs"), "--out", str(out),
            "--override", *FAST]
    assert lc.main(argv) == 0
    d = json.loads(out.read_text())
    run = d["runs"]["k2_seed0"]
    assert run["n_starts"] == 2 and run["n_train_graphs"] + run["n_val_graphs"] == 2
    assert d["sets"] == {"held_out": 1, pool.name: 3} and len(d["test_seeds"]) == 1
    assert d["set_conditions"]["held_out"]["phi"] == pytest.approx(0.83)
    held = run["scores"]["held_out"]
    assert held["n_starts"] == 1 and 0.0 <= held["accuracy"] <= 1.0
    assert run["scores"][pool.name]["n_starts"] == 3

    def no_training(*a, **k):
        raise AssertionError("a finished (size, seed) was trained again")

    monkeypatch.setattr(lc, "train_model", no_training)
    assert lc.main(argv) == 0 and json.loads(out.read_text())["runs"] == d["runs"]
    with pytest.raises(SystemExit, match="another pool, split or overrides"):
        lc.main([*argv, "trainer.max_epochs=3"])


def test_step_labels_compares_the_same_packings_at_two_steps(tmp_path, load_script):
    """scripts/results/step_labels.py (issue 19 section 4): the same two packings sampled at two
    time steps give per-start statistics at each; the geometric rule reproduces the simulator's
    labels at both steps (independent of the step); a condition compared with itself differs by
    exactly nothing; an arrested start is counted and left out of the flowing means."""
    from fcn_gnn.conditions import Condition
    from fcn_gnn.studies import sample_conditions

    sl = load_script("results/step_labels")

    def cond(disp_max):
        return Condition("smoke", "test", "test_phi0.8", dict(
            n_particles=40, phi=0.78, stress=10.0, mu_s=0.5, disp_max=disp_max),
            dict(mode="steady", n_frames=2, warmup_strain=0.02, frame_interval=0.01), (1000, 1001))

    coarse, fine = cond(2e-3), cond(1e-3)
    sample_conditions([coarse, fine], tmp_path, 1, log=lambda m: None)
    res = sl.compare(coarse, fine, tmp_path)
    assert set(res["steps"]) == {"0.002", "0.001"} and res["seeds"] == [1000, 1001]
    for st in res["steps"].values():
        assert st["n_starts"] == 2 and st["n_arrested"] == 0
        s = st["summary"]
        assert s["gap_exact_accuracy"]["mean"] == 1.0 and s["prevalence"]["n_starts"] == 2
        assert 0.0 < s["prevalence"]["mean"] <= 1.0 and s["Z_mu"]["mean"] > 0.0
    assert set(res["difference"]) == set(sl.STATS)
    same = sl.compare(coarse, coarse, tmp_path)["difference"]
    assert all(d["fine_minus_coarse"] == 0.0 for d in same.values())
    # one start rewritten as arrested: counted, and out of the flowing means
    p = jobs.condition_paths(fine, tmp_path, False)[0]
    _mark_arrested(p)
    st = sl.compare(coarse, fine, tmp_path)["steps"]["0.001"]
    assert st["n_arrested"] == 1 and st["summary"]["Z_mu"]["n_starts"] == 1
    assert st["summary"]["Z_mu"]["se"] is None
    # docs/studies.md's table of it: one line per step, the moved statistics named
    from fcn_gnn.report import step_labels_markdown

    f = tmp_path / "step_labels.json"
    f.write_text(json.dumps({"command": "CMD", "conditions": [res], "missing": ["test_x"]}))
    md = step_labels_markdown(f)
    assert md.count("| test_phi0.8 | ") == 2 and "| 0.002 | 2 (0) |" in md
    assert "(`CMD`)" in md and "Not in the cache at both steps yet: test_x." in md
    assert "Starts arrested: test_phi0.8 0 of 2 at 0.002, 0 of 2 at 0.001." in md
    z = {k: v["z"] for k, v in res["difference"].items() if v and v["z"] is not None}
    moved = [k for k, v in z.items() if abs(v) > 2]
    assert ("nothing." in md) == (not moved)
    assert step_labels_markdown(tmp_path / "none.json") == ""


def test_large_system_line_reports_arrests_rheology_and_scores(tmp_path):
    """docs/studies.md opens with a line per larger-N test condition: its arrest counts, eta_r
    and Z_mu over starts, and the N = 400 models' scores on it (only the rows at that N)."""
    from fcn_gnn.report import large_system_markdown
    from fcn_gnn.studies import STUDIES

    d = tmp_path / "phi_sigma"
    d.mkdir()
    te = {"phi": 0.8, "stress": 10.0, "mu_s": 0.5, "mu_r": 0.0}
    rheo = {"test_phi0.8_stress10_N1600": {
        "role": "test", "params": te, "n_particles": 1600, "n_starts": 4, "n_arrested": 1,
        "n_resumed_episodes": 2, "eta_r": 1074.3, "eta_r_err": 88.6, "Z_mu": 2.302,
        "Z_mu_err": 0.012, "state": "flowing"},
        "test_phi0.8_stress10": {"role": "test", "params": te, "n_particles": 400,
                                 "n_starts": 4, "eta_r": 955.0, "eta_r_err": 130.0,
                                 "Z_mu": 2.26, "Z_mu_err": 0.07}}
    rows = [{"train": {**te, "phi": 0.7}, "test": te, "inputs": "paper", "model": "deepgcn",
             "accuracy": acc, "accuracy_ci": [acc - 2e-4, acc + 1e-4], "ci_over": "starts",
             "n_starts": 4, "n_particles": n} for n, acc in ((1600, 0.9991), (400, 0.9500))]
    (d / "rheology.json").write_text(json.dumps(rheo))
    (d / "summary.json").write_text(json.dumps(rows))
    md = large_system_markdown(tmp_path, {"phi_sigma": STUDIES["phi_sigma"]})
    assert md.count("\n* ") == 1 and "(test_phi0.8_stress10_N1600)" in md
    assert "1 of 4 independent starts arrest, 2 slow episodes resumed" in md
    assert "η_r 1074 ± 89" in md and "γ = 1–1.2" in md
    assert "train phi = 0.7: 0.9991 [0.9989, 0.9992]" in md and "0.9500" not in md
    assert large_system_markdown(tmp_path / "none", {"phi_sigma": STUDIES["phi_sigma"]}) == ""
