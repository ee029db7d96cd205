"""The study runner (fcn_gnn.study) on the tiny `smoke` grid: outputs and their exact keys,
models loadable by the predictor, resume (finished jobs skipped, an interrupted training
continued from its checkpoint, bit-identical to an uninterrupted one), the seed-overlap
guard, jammed test conditions, the strain study's grid, and the submitit launcher path."""

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import fcn_gnn.fit as fit_mod
import fcn_gnn.study_job as job_mod
from fcn_gnn.jobs import compose_train_cfg, condition_graphs, condition_jammed, condition_paths
from fcn_gnn.report import SUMMARY_KEYS
from fcn_gnn.studies import STUDIES, check_disjoint
from fcn_gnn.study import StudyError, run_study

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]
FAST = ["trainer.max_epochs=3", "trainer.patience=100", "model.hidden=8"]


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("study_cache")


@pytest.fixture(scope="module")
def smoke(tmp_path_factory, cache):
    """One full smoke study (2 training conditions x 2 input sets, 2 jobs in parallel)."""
    results = tmp_path_factory.mktemp("results")
    res = run_study("smoke", results, cache, jobs=2, overrides=FAST, console=False)
    return results, res


def _load_rows(results):
    return json.loads((results / "smoke" / "summary.json").read_text())


def test_smoke_study_writes_every_output_with_the_issue_keys(smoke):
    results, res = smoke
    out = results / "smoke"
    rows = _load_rows(results)
    # 2 training conditions x 2 test conditions x 2 input sets x 4 models
    assert len(rows) == 2 * 2 * 2 * 4 == len(res["rows"])
    for r in rows:
        want = set(SUMMARY_KEYS) - ({"model_dir"} if r["model"] != "deepgcn" else set())
        assert set(r) == want | {"ci_over", "n_starts", "state", "n_arrested",
                                 "n_resumed_episodes"}, r
        # no start of the smoke grid arrests (arrest rule 2: fcn_gnn.study.RULE_VERSION)
        assert (r["state"], r["n_arrested"], r["n_resumed_episodes"]) == ("flowing", 0, 0)
        # the interval resamples independent starts; the smoke grid tests one start: none
        assert r["ci_over"] == "starts" and r["n_starts"] == 1 and r["accuracy_ci"] is None
        for side in ("train", "test"):
            assert set(r[side]) == {"phi", "stress", "mu_s", "mu_r"}
        assert r["inputs"] in ("paper", "engineered")
        assert r["jammed"] is False and r["n_particles"] == 40
        assert 0.0 <= r["accuracy"] <= 1.0
        assert r["n_graphs"] == 2 and r["n_train_graphs"] == 9  # 3 of 4 starts x 3 frames
    assert {r["model"] for r in rows} == {"deepgcn", "gap_exact", "gap_fitted", "majority"}
    # on clean positions the exact CLM rule reproduces the simulator's labels
    assert all(r["accuracy"] == 1.0 for r in rows if r["model"] == "gap_exact")
    for f in ("summary.csv", "summary.md", "accuracy_vs_phi.png", "rheology_vs_phi.png",
              "rheology.json", "cost.json", "study.log"):
        assert (out / f).is_file(), f
    md = (out / "summary.md").read_text()
    assert "inputs = paper" in md and "inputs = engineered" in md
    cost = json.loads((out / "cost.json").read_text())
    for phase in ("sampling", "training", "evaluation"):
        assert cost[phase]["cpu_s"] > 0 and cost[phase]["wall_s"] > 0, phase
    assert cost["data_files"] == 10 and cost["jobs_finished"] == 4
    rheo = json.loads((out / "rheology.json").read_text())
    assert rheo["train_phi0.7"]["n_starts"] == 4 and rheo["train_phi0.7"]["eta_r"] > 0


def test_study_models_load_into_the_predictor_and_reproduce_the_rows(smoke, cache):
    from fcn_gnn.dataset import graph_kwargs
    from fcn_gnn.predict import FCNPredictor

    results, _ = smoke
    rows = [r for r in _load_rows(results) if r["model"] == "deepgcn"]
    row = next(r for r in rows if r["inputs"] == "engineered" and r["test"]["phi"] == 0.74
               and r["train"]["phi"] == 0.7)
    pred = FCNPredictor.load(ROOT / row["model_dir"])
    assert pred.meta["train_condition"] == "train_phi0.7" and pred.meta["inputs"] == "engineered"
    cond = next(c for c in STUDIES["smoke"].conditions() if c.name == "test_phi0.74")
    cfg = compose_train_cfg("engineered", FAST)
    graphs = condition_graphs(cond, condition_paths(cond, cache, False), graph_kwargs(cfg))
    acc = np.mean([np.mean(pred.predict(g.pos.numpy(), g.radius.numpy(), g.box.numpy()[0],
                                        float(g.shift.item())) == (g.y.numpy() > 0.5))
                   for g in graphs])
    assert acc == pytest.approx(row["accuracy"])


def test_rerun_skips_finished_jobs_and_keeps_the_summary(smoke, cache):
    results, _ = smoke
    out = results / "smoke"
    before = (out / "summary.json").read_bytes()
    mtimes = {p: p.stat().st_mtime_ns for p in (out / "models").rglob("*") if p.is_file()}
    res = run_study("smoke", results, cache, jobs=2, overrides=FAST, console=False)
    assert res["ran_jobs"] == [] and len(res["skipped_jobs"]) == 4
    assert (out / "summary.json").read_bytes() == before
    assert {p: p.stat().st_mtime_ns for p in mtimes} == mtimes
    assert len(json.loads((out / "cost.json").read_text())["sittings"]) == 2
    # a damaged model folder is not 'finished': that job runs again (evaluated or retrained)
    w = out / "models" / "train_phi0.7__paper" / "weights.pt"
    data = bytearray(w.read_bytes())
    data[-5] ^= 0xFF
    w.write_bytes(bytes(data))
    res = run_study("smoke", results, cache, jobs=1, overrides=FAST, console=False)
    assert res["ran_jobs"] == ["train_phi0.7__paper"]
    assert (out / "summary.json").read_bytes() == before


def test_changed_trainer_config_retrains_instead_of_skipping(tmp_path, cache):
    kw = dict(cache_dir=cache, jobs=1, inputs=["engineered"], console=False)
    run_study("smoke", tmp_path, overrides=FAST, **kw)
    same = run_study("smoke", tmp_path, overrides=[*FAST, "trainer.progress=false"], **kw)
    assert same["ran_jobs"] == []  # progress bars do not change the result
    res = run_study("smoke", tmp_path, overrides=[*FAST, "trainer.max_epochs=2"], **kw)
    assert sorted(res["ran_jobs"]) == ["train_phi0.74__engineered", "train_phi0.7__engineered"]
    rec = json.loads((tmp_path / "smoke/rows/train_phi0.7__engineered.json").read_text())
    assert rec["fit"]["epochs_run"] == 2 and rec["fit"]["resumed_from_epoch"] == 0
    assert "trainer config or the training data changed" in (tmp_path / "smoke/study.log").read_text()


def test_changed_sampling_retrains_even_from_a_committed_model(tmp_path, cache, monkeypatch):
    """Data sampled another way (here another disp_max, as when the time-step rule changed) have
    another cache key: the finished job is not skipped and its model is not reused, even with
    the runs/ folder gone (a fresh checkout holds only the committed models and rows); until
    it runs again its rows are left out of the summary."""
    import shutil

    kw = dict(cache_dir=cache, jobs=1, inputs=["engineered"], console=False, overrides=FAST)
    run_study("smoke", tmp_path, **kw)
    rows = tmp_path / "smoke/rows/train_phi0.7__engineered.json"
    old = json.loads(rows.read_text())["data_keys"]
    assert set(old) == {"train_phi0.7", "test_phi0.7", "test_phi0.74"}
    smoke = STUDIES["smoke"]
    monkeypatch.setitem(STUDIES, "smoke", dataclasses.replace(
        smoke, base={**smoke.base, "disp_max": 1e-3}))
    # until the jobs run again, their rows (data of the other sampling) are out of the summary
    from fcn_gnn.study import write_outputs

    assert write_outputs("smoke", tmp_path / "smoke") == []
    assert json.loads((tmp_path / "smoke/summary.json").read_text()) == []
    shutil.rmtree(tmp_path / "smoke/runs")
    res = run_study("smoke", tmp_path, **kw)
    assert sorted(res["ran_jobs"]) == ["train_phi0.74__engineered", "train_phi0.7__engineered"]
    rec = json.loads(rows.read_text())
    assert all(rec["data_keys"][k] != old[k] for k in old)
    assert "reloaded" not in rec["fit"] and rec["fit"]["epochs_run"] == 3


def test_interrupted_training_resumes_from_its_checkpoint(tmp_path, cache, monkeypatch):
    kw = dict(cache_dir=cache, jobs=1, inputs=["paper"], console=False,
              overrides=["trainer.max_epochs=4", "trainer.patience=100", "model.hidden=8"])
    ref = run_study("smoke", tmp_path / "ref", **kw)
    real = fit_mod.run_epoch
    calls = {"n": 0}

    def flaky(*a, **k):  # dies in the third epoch of the first job (2 calls per epoch)
        calls["n"] += 1
        if calls["n"] == 5:
            raise KeyboardInterrupt("simulated interruption")
        return real(*a, **k)

    monkeypatch.setattr(fit_mod, "run_epoch", flaky)
    with pytest.raises(KeyboardInterrupt):
        run_study("smoke", tmp_path / "cut", **kw)
    monkeypatch.setattr(fit_mod, "run_epoch", real)
    cut = tmp_path / "cut" / "smoke"
    assert not (cut / "rows").exists() or not list((cut / "rows").glob("*.json"))
    ck = torch.load(cut / "runs/train_phi0.7__paper/checkpoints/last.pt", weights_only=True)
    assert ck["epoch"] == 1
    res = run_study("smoke", tmp_path / "cut", **kw)
    assert sorted(res["ran_jobs"]) == ["train_phi0.74__paper", "train_phi0.7__paper"]
    rec = json.loads((cut / "rows/train_phi0.7__paper.json").read_text())
    assert rec["fit"]["resumed_from_epoch"] == 2 and rec["fit"]["epochs_run"] == 4
    strip = lambda rows: [{k: v for k, v in r.items() if k != "model_dir"} for r in rows]  # noqa: E731
    assert strip(res["rows"]) == strip(ref["rows"])  # bit-identical to the uninterrupted run
    assert "resumed training at epoch 2" in (cut / "study.log").read_text()


def test_seed_overlap_guard_stops_before_anything_runs(tmp_path, monkeypatch):
    smoke = STUDIES["smoke"]
    bad = dataclasses.replace(smoke, name="bad", test_seeds=(3, 1000))  # seed 3 trains too
    with pytest.raises(ValueError, match=r"test_phi0.7 seed 3 shares its packing with "
                                         r"training condition train_phi0.7"):
        check_disjoint(bad.conditions())
    monkeypatch.setitem(STUDIES, "bad", bad)
    with pytest.raises(ValueError, match="disjoint from every training start"):
        run_study("bad", tmp_path / "results", tmp_path / "cache", console=False)
    assert not (tmp_path / "cache").exists() and not (tmp_path / "results").exists()
    # another phi is another packing: no overlap
    check_disjoint(dataclasses.replace(smoke, test_seeds=(3,), groups=(
        ({}, [{"phi": 0.70}], [{"phi": 0.74}]),)).conditions())


def test_jammed_test_condition_is_reported_not_dropped(tmp_path, cache, monkeypatch):
    real = condition_jammed
    # the cache key of test_phi0.74 (its runs' folder), as the sampler computes it
    from fcn_gnn.sample import run_path

    c = next(c for c in STUDIES["smoke"].conditions() if c.name == "test_phi0.74")
    samp = dict(c.sampling)
    key = run_path(cache, c.sim_config(), samp.pop("mode"), samp.pop("n_frames"), 1000,
                   **samp).parent.name
    monkeypatch.setattr(job_mod, "condition_jammed", lambda p: (True, 1, 1) if key in str(p[0])
                        else real(p))
    res = run_study("smoke", tmp_path, cache, jobs=1, inputs=["paper"], overrides=FAST,
                    console=False)
    jam = [r for r in res["rows"] if r["test"]["phi"] == 0.74]
    assert len(jam) == 2 * 4
    for r in jam:
        assert r["jammed"] is True and r["accuracy"] is None and r["mcc"] is None
        assert r["accuracy_ci"] is None and r["prevalence"] is None
    assert all(not r["jammed"] and r["accuracy"] is not None for r in res["rows"]
               if r["test"]["phi"] == 0.7)
    assert "shear-jammed" in (tmp_path / "smoke" / "summary.md").read_text()


def test_study_option_errors(tmp_path):
    with pytest.raises(StudyError, match=r"study 'nope' is unknown: allowed \["):
        run_study("nope", tmp_path, console=False)
    with pytest.raises(StudyError, match=r"jobs=0 is invalid"):
        run_study("smoke", tmp_path, jobs=0, console=False)
    with pytest.raises(StudyError, match=r"groups \['stress7'\] are not groups.*allowed"):
        run_study("smoke", tmp_path, tmp_path / "c", groups=["stress7"], console=False)
    # a stray word after the options (a second group after one --group) is no trainer
    # override: named, with the way to give several groups
    with pytest.raises(StudyError, match=r"trainer override is invalid: .*'stress50'.*"
                                         r"KEY=VALUE.*repeat --group"):
        run_study("smoke", tmp_path, tmp_path / "c", sample=False, overrides=["stress50"],
                  console=False)


def test_strain_study_grid():
    st = STUDIES["strain"]
    check_disjoint(st.conditions())
    (fixed, trains, tests), = st.group_conditions()
    assert [c.name for c in trains] == ["train_strain0.04", "train_strain1"]
    strains = [c.params("strain")["strain"] for c in tests]
    assert strains == [0.04, 0.1, 0.2, 0.35, 0.5, 1.0, 2.0, 5.0]
    assert all(c.n_graphs == 80 for c in tests)
    assert all(set(c.params("strain")) == {"phi", "stress", "mu_s", "mu_r", "strain"}
               for c in [*trains, *tests])
    # 80 graphs per strain from 80 starts (transient strains) and 20 starts (steady ones)
    starts = {c.sampling["n_frames"] * len(c.seeds) for c in tests}
    assert starts == {80, 20}
    assert [c.params("strain")["strain"] for c in trains] == [0.04, 1.0]


def test_submitit_local_launcher_trains_and_the_predictor_runs(tmp_path, cache):
    """The cluster path: Hydra's submitit launcher (submitit_local runs the Slurm code path on
    this machine) on the tiny +exp=smoke; then the saved model labels a configuration."""
    sweep = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "fcn_gnn.train", "-m", "+exp=smoke",
           "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=5",
           "hydra.launcher.cpus_per_task=1", "trainer.max_epochs=2", "trainer.progress=false",
           "plots=false", f"data.cache_dir={cache}", f"hydra.sweep.dir={sweep}", "seed=0,1"]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)
    assert p.returncode == 0, p.stderr[-3000:]
    assert list((sweep / ".submitit").rglob("*_result.pkl"))  # submitit ran the jobs
    from fcn_gnn.io import read_run
    from fcn_gnn.predict import FCNPredictor

    runs = sorted(sweep.glob("*/metrics.json"))
    assert len(runs) == 2
    pred = FCNPredictor.load(runs[0].parent / "model")
    run = read_run(next(Path(cache).glob("*/seed_1000.h5")))
    f = run.frames[0]
    labels = pred.predict(f.positions, f.radii, f.box, f.shift)
    assert labels.shape == (len(f.radii),) and labels.dtype == bool
    proba = pred.predict_proba(f.positions, f.radii, f.box, f.shift)
    assert np.array_equal(proba > 0.5, labels)


def test_studies_doc_is_generated_from_the_summaries(smoke, tmp_path):
    import shutil

    from fcn_gnn.report import write_studies_doc

    results, _ = smoke
    shutil.copytree(results / "smoke", tmp_path / "demo")
    doc = write_studies_doc(tmp_path, tmp_path / "docs" / "studies.md",
                            {"demo": STUDIES["smoke"], "phi_sigma": STUDIES["phi_sigma"]})
    text = doc.read_text()
    assert "python -m fcn_gnn.study demo" in text and "python -m fcn_gnn.study phi_sigma" in text
    assert "no `results/phi_sigma/summary.json`" in text
    rows = _load_rows(results)
    r = next(r for r in rows if r["model"] == "gap_fitted" and r["inputs"] == "paper"
             and r["test"]["phi"] == 0.74 and r["train"]["phi"] == 0.7)
    assert f"{r['accuracy']:.4f} [n/a] / {r['mcc']:.3f}" in text  # one test start: no interval
    assert "](../demo/accuracy_vs_phi.png)" in text and "| training |" in text


def test_no_sample_skips_conditions_missing_from_the_cache(tmp_path):
    res = run_study("smoke", tmp_path / "r", tmp_path / "empty_cache", sample=False,
                    console=False)
    assert sorted(res["missing_data"]) == sorted(c.name for c in STUDIES["smoke"].conditions())
    assert res["ran_jobs"] == [] and res["rows"] == []
    assert json.loads((tmp_path / "r/smoke/summary.json").read_text()) == []
    assert not list((tmp_path / "empty_cache").rglob("*.h5"))


def test_study_command_line(tmp_path):
    base = [sys.executable, "-m", "fcn_gnn.study", "smoke", "--results", str(tmp_path),
            "--cache-dir", str(tmp_path / "c"), "--no-sample"]
    p = subprocess.run(base + ["--group", "stress7"], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2 and "groups ['stress7'] are not groups of study 'smoke'" in p.stderr
    p = subprocess.run(base + ["--model", "paper", "trainer.max_epochs=1"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "--model 'paper' is invalid: INPUTS=NAME" in p.stderr
    p = subprocess.run(base + ["trainer.max_epochs=1"], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "0 rows" in p.stdout and (tmp_path / "smoke" / "study.log").is_file()


def test_strain_test_conditions_select_their_frames_from_shared_runs(tmp_path):
    """Two test conditions of one strains-mode run (one transient strain, one steady strain
    with the frames after it) each get exactly their frames."""
    from fcn_gnn.conditions import Condition

    sim = {**STUDIES["smoke"].conditions()[0].sim, "n_particles": 16, "phi": 0.6}
    samp = dict(mode="strains", n_frames=2, strains=[0.01, 0.03], frames_after=2,
                steady_from=0.03, frame_interval=0.01, rheology_interval=0.01)
    a = Condition("demo", "test", "test_strain0.01", sim, samp, (1000,),
                  {"strain": 0.01, "window": 0.0})
    b = Condition("demo", "test", "test_strain0.03", sim, samp, (1000,),
                  {"strain": 0.03, "window": 0.02})
    assert a.n_graphs == 2 and b.n_graphs == 6
    pa = condition_paths(a, tmp_path, True)
    assert condition_paths(b, tmp_path, False) == pa  # the same run file serves both
    gkw = dict(node_features="radius", edge_features="paper", max_gap=0.5)
    ga, gb = condition_graphs(a, pa, gkw), condition_graphs(b, pa, gkw)
    assert len(ga) == a.n_graphs and len(gb) == b.n_graphs
    np.testing.assert_allclose([g.strain.item() for g in ga], [0.01, 0.01], atol=1e-9)
    np.testing.assert_allclose([g.strain.item() for g in gb], [0.03, 0.04, 0.05] * 2, atol=1e-9)
    assert len({int(g.packing_seed.item()) for g in gb}) == 2  # two independent starts
    assert condition_jammed(pa) == (False, 0, 2)


@pytest.mark.parametrize("frames_of", ["no start", "one start"])
def test_training_condition_whose_starts_all_jammed_is_reported(tmp_path, cache, monkeypatch,
                                                                frames_of):
    """A training condition whose every start shear-jammed, before its first frame or with the
    frames of a single start (taken while it flowed: too few starts to split by start), has no
    model: the runner reports it (result and cost.json) and finishes the other jobs."""
    real_graphs, real_jammed = condition_graphs, condition_jammed

    def graphs(c, p, kw):
        if c.name != "train_phi0.74":
            return real_graphs(c, p, kw)
        if frames_of == "no start":
            return []
        g = real_graphs(c, p, kw)
        return [x for x in g if int(x.seed.item()) == int(g[0].seed.item())]

    monkeypatch.setattr(job_mod, "condition_graphs", graphs)

    def jammed(paths):
        # the training condition's runs: every start jammed
        return (True, len(paths), len(paths)) if jam_paths == list(map(str, paths)) \
            else real_jammed(paths)

    c = next(c for c in STUDIES["smoke"].conditions() if c.name == "train_phi0.74")
    from fcn_gnn.sample import run_path

    samp = dict(c.sampling)
    mode, n = samp.pop("mode"), samp.pop("n_frames")
    jam_paths = [str(run_path(cache, c.sim_config(), mode, n, s, **samp)) for s in c.seeds]
    monkeypatch.setattr(job_mod, "condition_jammed", jammed)
    res = run_study("smoke", tmp_path, cache, jobs=1, inputs=["paper"], overrides=FAST,
                    console=False)
    n_frames = 0 if frames_of == "no start" else c.sampling["n_frames"]
    assert n_frames > 1 or frames_of == "no start"
    assert res["untrainable"] == [{"train": "train_phi0.74", "inputs": "paper",
                                   "jammed_starts": 4, "starts": 4, "frames": n_frames}]
    assert {r["train"]["phi"] for r in res["rows"]} == {0.7}  # the other job finished
    cost = json.loads((tmp_path / "smoke" / "cost.json").read_text())
    assert cost["sittings"][-1]["untrainable"] == res["untrainable"]
    assert "shear-jammed" in (tmp_path / "smoke" / "study.log").read_text()


def test_half_turn_augment_trains_a_study_job_on_the_doubled_split(smoke, tmp_path, cache):
    """``data.half_turn_augment=true`` reaches a study job's training (the one trainer,
    fcn_gnn.trainer.training_split), not only its hash: the rows count twice the training
    graphs and the model differs from the unaugmented one of the same config otherwise."""
    from fcn_common.fileio import sha256_file

    results, _ = smoke
    res = run_study("smoke", tmp_path, cache, jobs=1, inputs=["engineered"], console=False,
                    overrides=[*FAST, "data.half_turn_augment=true"])
    assert sorted(res["ran_jobs"]) == ["train_phi0.74__engineered", "train_phi0.7__engineered"]
    assert {r["n_train_graphs"] for r in res["rows"]} == {18}  # 2 x (3 of 4 starts x 3 frames)
    key = "train_phi0.7__engineered"
    plain = json.loads((results / "smoke/rows" / f"{key}.json").read_text())
    aug = json.loads((tmp_path / "smoke/rows" / f"{key}.json").read_text())
    assert aug["config_hash"] != plain["config_hash"]
    meta = json.loads((tmp_path / "smoke/models" / key / "model.json").read_text())["meta"]
    assert meta["n_train_graphs"] == 18
    assert sha256_file(tmp_path / "smoke/models" / key / "weights.pt") != sha256_file(
        results / "smoke/models" / key / "weights.pt")


def test_rows_on_a_test_condition_sampled_another_way_leave_the_summary():
    """A job's rows on a test condition whose data were sampled under another definition (its
    recorded cache key is not the condition's key now: here phi = 0.80 before it moved to the
    near-jamming step) leave the summary with their rheology entry; the others, and the
    arrested condition's rows at the same phi, stay."""
    from fcn_gnn.study import _drop_stale_tests

    (_, _, tests), = [g for g in STUDIES["phi_sigma"].group_conditions()
                      if g[0] == {"stress": 100.0}]
    flow80 = next(c for c in tests if c.name == "test_phi0.8_stress100")
    keys = {c.name: c.data_key() for c in tests}
    rows = [{"test": c.params("phi"), "state": "arrested" if c.arrested else "flowing",
             "model": "deepgcn", "n_particles": c.sim["n_particles"]} for c in tests]
    rows.append({"test": flow80.params("phi"), "model": "majority",  # rule 1: no state
                 "n_particles": 400})
    rec = {"rows": rows, "data_keys": keys, "rheology": {c.name: {} for c in tests}}
    assert _drop_stale_tests("phi_sigma", "job", rec, tests) is rec
    old = {**rec, "data_keys": {**keys, flow80.name: "0123456789abcdef"}}
    got = _drop_stale_tests("phi_sigma", "job", old, tests)
    assert len(got["rows"]) == len(tests) - 1 and flow80.name not in got["rheology"]
    assert {(r["test"]["phi"], r["state"]) for r in got["rows"]} == {
        (c.params("phi")["phi"], "arrested" if c.arrested else "flowing")
        for c in tests if c is not flow80}
