"""The studies beyond the paper (fcn_gnn.beyond) at smoke scale (N = 40, a few frames, 2
epochs): outputs and row keys, models loadable by the predictor and reproducing their rows,
the edge-level and future-strain baselines against hand checks, the size study's cost fields,
resume, errors; and the hand-made features (fcn_gnn.features) against brute force."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from noise_stats import assert_isotropic_gaussian

from fcn_env.geometry import min_image_array
from fcn_gnn import beyond, beyond_jobs
from fcn_gnn.beyond_report import write_doc
from fcn_gnn.beyond_specs import spec
from fcn_gnn.edge_models import EdgeFitted, EdgeMajority, EdgeRule, pair_scores
from fcn_gnn.features import (
    COUNT_THRESHOLDS,
    N_NODE_FEATURES,
    FeatureMLP,
    K,
    edge_features,
    edge_labels_of,
    node_features,
    pair_index,
)
from fcn_gnn.jobs import StudyError
from fcn_gnn.metrics import binary_metrics, mcc_interval
from fcn_gnn.report import SUMMARY_KEYS

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """The five studies at smoke scale, in dependency order (edges and sliding need noise's
    models)."""
    cache = tmp_path_factory.mktemp("beyond_cache")
    results = tmp_path_factory.mktemp("beyond_results")
    res = {s: beyond.run(s, "smoke", results, cache, jobs=1, console=False)
           for s in ("noise", "edges", "sliding", "future", "size")}
    return results, cache, res


def _rows(results, study):
    return json.loads((results / study / "summary.json").read_text())


def _check_keys(r, extra=()):
    want = set(SUMMARY_KEYS) - ({"model_dir"} if r["model"] != "deepgcn" else set())
    assert set(r) == want | {"level", "mcc_ci", "ci_over", "n_starts", *extra}, r
    if r["mcc"] is not None:
        # intervals resample independent starts: none from a single start
        assert r["ci_over"] == "starts" and r["n_starts"] >= 1
        lo, hi = r["mcc_ci"]
        if r["n_starts"] < 2:
            assert lo is None and hi is None and r["accuracy_ci"] is None
        else:
            assert -1.0 <= lo <= hi <= 1.0


def test_noise_study_rows_models_and_outputs(smoke):
    results, _, res = smoke
    rows = _rows(results, "noise")
    sp = spec("noise", "smoke")
    levels = list(sp["levels"])
    # per level: 2 tests x 5 models; mixture: 2 levels x 2 tests x 5 models
    assert len(rows) == len(levels) * 2 * 5 + len(levels) * 2 * 5
    for r in rows:
        _check_keys(r)
        assert r["level"] == "node" and r["n_particles"] == 40
        assert r["test"]["noise_sigma"] in levels
        if isinstance(r["train"]["noise_sigma"], list):
            assert r["train"]["noise_sigma"] == levels
        else:  # a per-level model is tested at its own level only
            assert r["train"]["noise_sigma"] == r["test"]["noise_sigma"]
        if r["n_starts"] >= 2:
            lo, hi = r["accuracy_ci"]
            assert 0.0 <= lo <= r["accuracy"] <= hi <= 1.0
    assert {r["model"] for r in rows} == {"deepgcn", "features_mlp", "gap_fitted",
                                           "gap_exact", "majority"}
    out = results / "noise"
    for f in ("summary.json", "summary.csv", "summary.md", "mcc_vs_noise.png", "cost.json"):
        assert (out / f).is_file(), f
    header = (out / "summary.csv").read_text().splitlines()[0].split(",")
    assert "train.noise_sigma" in header and "test.noise_sigma" in header and "level" in header
    cost = json.loads((out / "cost.json").read_text())
    assert cost["totals"]["training_cpu_s"] > 0 and len(cost["jobs"]) == len(levels) + 1


def test_noise_models_load_and_reproduce_their_rows(smoke):
    from fcn_gnn.predict import FCNPredictor

    results, cache, _ = smoke
    sp = spec("noise", "smoke")
    lev = sp["levels"][-1]
    row = next(r for r in _rows(results, "noise") if r["model"] == "deepgcn"
               and r["train"]["noise_sigma"] == lev and r["test"]["phi"] == 0.74)
    pred = FCNPredictor.load(row["model_dir"])
    cond = next(c for c in sp["tests"] if c.sim["phi"] == 0.74)
    graphs, _ = beyond_jobs.load_condition(cond, cache, lev, beyond_jobs.TEST_NOISE_SEED)
    m = beyond_jobs.node_scores(pred.predict_graphs(graphs), graphs)
    assert m["accuracy"] == pytest.approx(row["accuracy"], abs=1e-12)
    assert m["mcc"] == pytest.approx(row["mcc"], abs=1e-12)
    # the noisy inputs differ from the clean ones by noise of std sigma in each coordinate:
    # every graph of the condition under 5 noise seeds (the rows' and 4 more), Lees-Edwards
    # minimum image (wrapped particles count), n = 5 x 2 graphs x 40 = 400 per axis: std within
    # 5 standard errors (18 %), means and x-y correlation within 5 of 0
    clean, _ = beyond_jobs.load_condition(cond, cache)
    d = []
    for seed in range(beyond_jobs.TEST_NOISE_SEED, beyond_jobs.TEST_NOISE_SEED + 5):
        noisy, _ = beyond_jobs.load_condition(cond, cache, lev, seed)
        for g, c in zip(noisy, clean, strict=True):
            d.append(min_image_array((g.pos - c.pos).numpy(), g.box.numpy().ravel(),
                                     float(g.shift)))
    d = np.concatenate(d)
    assert len(d) >= 400
    assert_isotropic_gaussian(d, lev)


def test_edge_study_rule_is_exact_on_clean_pairs_and_not_under_noise(smoke):
    results, _, res = smoke
    rows = _rows(results, "edges")
    for r in rows:
        _check_keys(r)
        assert r["level"] == "edge"
    clean = [r for r in rows if r["model"] == "gap_exact" and r["test"]["noise_sigma"] == 0]
    assert clean and all(r["mcc"] == 1.0 and r["accuracy"] == 1.0 for r in clean)
    noisy = [r for r in rows if r["model"] == "gap_exact" and r["test"]["noise_sigma"] == 1e-2]
    assert noisy and all(r["mcc"] < 0.9 for r in noisy)
    # the edge prevalence is that of the pairs, not of the particles
    node = {(r["test"]["phi"]): r["prevalence"] for r in _rows(results, "noise")
            if r["model"] == "majority"}
    for r in clean:
        assert r["prevalence"] < node[r["test"]["phi"]]
    assert (results / "edges" / "edge_mcc_vs_noise.png").is_file()


def test_edge_baselines_against_hand_counts(smoke):
    _, cache, _ = smoke
    sp = spec("noise", "smoke")
    graphs, _ = beyond_jobs.load_condition(sp["train"], cache)
    g = graphs[0]
    p = pair_index(g)
    ei = g.edge_index.numpy()
    assert np.all(ei[0, p] < ei[1, p]) and 2 * len(p) == ei.shape[1]
    # the rule on clean pairs is the simulator's state: frictional pairs = contacts with state >= 2
    pred = EdgeRule().predict(g)
    assert np.array_equal(pred, edge_labels_of(g))
    assert int(pred.sum()) == int(np.sum(g.fcn_states.numpy() >= 2))
    fitted = EdgeFitted().fit(graphs)
    # scored on held-out graphs (the test conditions: the same stress, so the same CLM
    # threshold).  The fit cuts between training overlaps, exact over every cut, so a held-out
    # clean pair can only be misclassified if its overlap lies between its size class's fitted
    # threshold and the exact one F0 / (kn abar)
    thr = fitted.thresholds[0.0]
    assert thr.shape == (3,)
    held = [h for c in sp["tests"] for h in beyond_jobs.load_condition(c, cache)[0]]
    assert held
    for h in held:
        p = pair_index(h)
        ei = h.edge_index.numpy()[:, p]
        ov = h.overlap.numpy().astype(np.float64)[p]
        rad = h.radius.numpy().astype(np.float64)
        assert float(h.lfdem) == 1.0
        exact = float(h.F0) / (float(h.kn) * 0.5 * (rad[ei[0]] + rad[ei[1]]))
        fit = thr[(rad[ei] > 1.2).sum(0)]  # class 0, 1, 2: that many large disks
        wrong = fitted.predict(h) != edge_labels_of(h)
        between = (ov > np.minimum(fit, exact)) & (ov <= np.maximum(fit, exact))
        assert not np.any(wrong & ~between)
    m = pair_scores([fitted.predict(x) for x in held], held)
    assert m["mcc"] > 0.9
    maj = EdgeMajority().fit(graphs)
    assert not maj.label and not maj.predict(g).any()


def test_sliding_study_rows_score_the_frictional_contacts(smoke):
    results, cache, _ = smoke
    rows = _rows(results, "sliding")
    assert {r["model"] for r in rows} == {"deepgcn", "features_mlp", "gap_fitted", "majority"}
    for r in rows:
        _check_keys(r, extra=("edge_target",))
        assert r["level"] == "edge" and r["edge_target"] == "sliding"
    # prevalence = sliding fraction of the clean simulation's frictional contacts (hand count)
    sp = spec("noise", "smoke")
    cond = sp["tests"][0]
    graphs, _ = beyond_jobs.load_condition(cond, cache, 0.0, beyond_jobs.TEST_NOISE_SEED)
    st = np.concatenate([g.fcn_states.numpy() for g in graphs])
    r = next(r for r in rows if r["model"] == "majority" and r["test"]["noise_sigma"] == 0
             and r["test"]["phi"] == cond.sim["phi"])
    assert r["prevalence"] == pytest.approx(np.sum(st == 3) / np.sum(st >= 2), abs=1e-12)
    assert r["n_graphs"] == len(graphs)
    assert (results / "sliding" / "sliding_mcc_vs_noise.png").is_file()
    header = (results / "sliding" / "summary.csv").read_text().splitlines()[0].split(",")
    assert "edge_target" in header


def test_pair_target_sliding_against_the_contact_list(smoke):
    from fcn_gnn.features import pair_states_of, pair_target

    _, cache, _ = smoke
    graphs, _ = beyond_jobs.load_condition(spec("noise", "smoke")["train"], cache)
    g = graphs[0]
    rows, y = pair_target(g, "sliding")
    ei = g.edge_index.numpy()[:, pair_index(g)]
    states = {tuple(sorted(map(int, pq))): int(s)
              for pq, s in zip(g.fcn_pairs.numpy().reshape(-1, 2), g.fcn_states.numpy(),
                               strict=True)}
    want = [k for k in range(ei.shape[1]) if states.get((int(ei[0, k]), int(ei[1, k])), 0) >= 2]
    assert rows.tolist() == want
    assert y.tolist() == [states[(int(ei[0, k]), int(ei[1, k]))] == 3 for k in want]
    assert np.array_equal(pair_states_of(g) >= 2, edge_labels_of(g))
    # the fitted threshold predicts sliding below it; majority = sticking when most stick
    fitted = EdgeFitted("sliding").fit(graphs)
    assert fitted.predict(g).shape == y.shape
    maj = EdgeMajority("sliding").fit(graphs)
    all_y = np.concatenate([pair_target(x, "sliding")[1] for x in graphs])
    assert maj.label == bool(2 * all_y.sum() > all_y.size)
    mlp = FeatureMLP("edge", target="sliding", max_epochs=2).fit(graphs)
    assert mlp.predict(g).shape == y.shape
    with pytest.raises(ValueError, match="pair target='slip' is invalid"):
        pair_target(g, "slip")
    with pytest.raises(ValueError, match="target='sliding' is invalid"):
        FeatureMLP("node", target="sliding")


def test_future_study_pairs_and_baselines(smoke):
    results, cache, _ = smoke
    rows = _rows(results, "future")
    for r in rows:
        _check_keys(r)
        assert r["test"]["delta_strain"] in (0.01, 0.02)
    assert {r["model"] for r in rows} >= {"persistence", "rule_now", "deepgcn"}
    # on clean positions the rule reproduces today's labels: rule_now == persistence
    for dg in (0.01, 0.02):
        a = next(r for r in rows if r["model"] == "persistence"
                 and r["test"]["delta_strain"] == dg)
        b = next(r for r in rows if r["model"] == "rule_now" and r["test"]["delta_strain"] == dg)
        assert a["accuracy"] == b["accuracy"] and a["mcc"] == b["mcc"]
        assert a["accuracy"] < 1.0  # the network has something to beat
    tr, te, k = spec("future", "smoke")["by_stress"][10.0][0.02]
    raw, _ = beyond_jobs.load_condition(te[0], cache)
    pairs = beyond_jobs.future_pairs(raw, k)
    assert len(pairs) == len(raw) - k  # one start
    by_frame = {int(g.frame.item()): g for g in raw}
    for h in pairs:
        f = int(h.frame.item())
        assert torch.equal(h.y, by_frame[f + k].y) and torch.equal(h.y_now, by_frame[f].y)
        assert torch.equal(h.pos, by_frame[f].pos)


def test_size_study_rows_and_costs(smoke):
    results, _, _ = smoke
    rows = _rows(results, "size")
    assert sorted({r["test"]["n_particles"] for r in rows}) == [40, 80]
    for r in rows:
        _check_keys(r)
        assert r["n_particles"] == r["test"]["n_particles"]
    gap = [r for r in rows if r["model"] == "gap_exact"]
    assert all(r["accuracy"] == 1.0 for r in gap)
    cost = json.loads((results / "size" / "cost.json").read_text())
    per = cost["jobs"]["smoke_paper"]["per_size"]
    assert set(per) == {"40", "80"}
    for v in per.values():
        assert v["sim_cpu_s_per_frame"] > 0 and v["predict_wall_s_per_config"] > 0


def test_rerun_skips_every_finished_job(smoke):
    results, cache, res = smoke
    before = {s: (results / s / "summary.json").read_text() for s in res}
    for s in ("noise", "edges", "sliding", "future", "size"):
        again = beyond.run(s, "smoke", results, cache, jobs=1, console=False)
        assert again["ran"] == [] and sorted(again["skipped"]) == sorted(res[s]["ran"])
        assert (results / s / "summary.json").read_text() == before[s]


def test_errors_name_the_parameter(tmp_path):
    with pytest.raises(StudyError, match="study 'nope' is unknown"):
        beyond.run("nope", "smoke", tmp_path, tmp_path, console=False)
    with pytest.raises(StudyError, match="--scale 'huge' is invalid"):
        beyond.run("noise", "huge", tmp_path, tmp_path, console=False)
    with pytest.raises(StudyError, match="jobs=0 is invalid"):
        beyond.run("noise", "smoke", tmp_path, tmp_path, jobs=0, console=False)
    with pytest.raises(ValueError, match="level='pair' is invalid"):
        FeatureMLP(level="pair")
    with pytest.raises(ValueError, match="hidden=0 is invalid"):
        FeatureMLP(hidden=0)
    assert beyond.main(["noise", "--scale", "smoke", "--jobs", "0",
                        "--results", str(tmp_path)]) == 2


def test_node_features_against_brute_force(smoke):
    _, cache, _ = smoke
    g = beyond_jobs.load_condition(spec("noise", "smoke")["train"], cache, 1e-3, 0)[0][0]
    f = node_features(g)
    n = int(g.num_nodes)
    assert f.shape == (n, N_NODE_FEATURES) and np.isfinite(f).all()
    src = g.edge_index[0].numpy()
    h = -g.overlap.numpy()
    rad = g.radius.numpy()
    for i in range(n):
        gaps = np.sort(h[src == i])[:K]
        got = f[i, 1:1 + 5 * K].reshape(K, 5)
        np.testing.assert_allclose(got[:len(gaps), 1], gaps / 0.05, rtol=1e-5, atol=1e-6)
        if len(gaps) < K:
            assert np.all(got[len(gaps):, 2] == 0.0)  # padding: no neighbour radius
        counts = f[i, 1 + 5 * K:1 + 5 * K + len(COUNT_THRESHOLDS)]
        assert list(counts) == [float(np.sum(h[src == i] < t)) for t in COUNT_THRESHOLDS]
        assert f[i, 0] == pytest.approx(rad[i])
    e = edge_features(g, node_extra=np.arange(n, dtype=float))
    assert e.shape[0] == len(pair_index(g))
    # symmetric in the pair's ends: the extras' sum, |difference|, min and max
    ei = g.edge_index.numpy()[:, pair_index(g)]
    np.testing.assert_allclose(e[:, -4], ei[0] + ei[1])
    np.testing.assert_allclose(e[:, -1], np.maximum(ei[0], ei[1]))


def test_feature_mlp_learns_the_clean_rule(smoke):
    _, cache, _ = smoke
    sp = spec("noise", "smoke")
    graphs, _ = beyond_jobs.load_condition(sp["train"], cache)
    tests, _ = beyond_jobs.load_condition(sp["tests"][1], cache)
    mlp = FeatureMLP("node", max_epochs=80, patience=20).fit(graphs)
    m = beyond_jobs.node_scores([mlp.predict(g) for g in tests], tests)
    maj = tests[0].y.numpy().mean()
    assert m["accuracy"] > max(maj, 1 - maj) + 0.05, m
    assert mlp.info["n_features"] == N_NODE_FEATURES


def test_mcc_interval_brackets_the_pooled_mcc():
    rng = np.random.default_rng(1)
    labels = [rng.random(50) < 0.4 for _ in range(30)]
    assert mcc_interval(labels, labels) == [1.0, 1.0]
    noisy = [np.where(rng.random(50) < 0.2, ~t, t) for t in labels]
    lo, hi = mcc_interval(labels, noisy)
    m = binary_metrics(labels, noisy)["mcc"]
    assert lo < m < hi and hi - lo < 0.2
    lo, hi = mcc_interval(labels, [rng.random(50) < 0.4 for _ in range(30)])
    assert lo < 0.0 < hi


def test_doc_is_generated_from_the_summaries(smoke, tmp_path):
    results, _, _ = smoke
    doc = write_doc(results, tmp_path / "docs" / "beyond.md").read_text()
    for s in beyond.STUDY_NAMES:
        assert f"python -m fcn_gnn.beyond {s}" in doc
    r = next(r for r in _rows(results, "edges") if r["model"] == "gap_fitted"
             and r["test"]["noise_sigma"] == 1e-2 and r["test"]["phi"] == 0.74)
    assert f"| 0.01 | {r['prevalence']:.3f} |" in doc and f"{r['mcc']:.3f} [n/a]" in doc
    assert "mcc_vs_noise.png" in doc and "| N | simulator CPU-s per unit strain" in doc
    assert "Not run yet" not in doc
    # scripts/results/noise_half_turn.py's table, where present, goes under the noise study
    extra = results / "noise" / "half_turn.json"
    extra.write_text(json.dumps({"_meta": {"command": "x", "date": "d", "cpu_s": 1.0},
                                 "rows": []}))
    try:
        doc = write_doc(results, tmp_path / "docs" / "beyond.md").read_text()
    finally:
        extra.unlink()
    assert doc.index("### Half-turn averaging") < doc.index("## edges")


def test_half_turn_paired_bootstrap(load_script):
    mod = load_script("results/noise_half_turn")
    rng = np.random.default_rng(2)
    labels = [rng.random(80) < 0.6 for _ in range(40)]
    noisy = [np.where(rng.random(80) < 0.25, ~t, t) for t in labels]
    starts = [i // 4 for i in range(40)]  # 10 independent starts, 4 frames each
    same = mod.paired(labels, noisy, noisy, starts)
    assert same["delta"] == 0.0 and same["delta_ci"] == [0.0, 0.0]
    assert same["mcc_plain"] == pytest.approx(binary_metrics(labels, noisy)["mcc"])
    assert (same["ci_over"], same["n_starts"]) == ("starts", 10)
    better = [np.where(rng.random(80) < 0.1, ~t, t) for t in labels]
    r = mod.paired(labels, noisy, better, starts)
    assert r["delta"] > 0 and 0 < r["delta_ci"][0] < r["delta"] < r["delta_ci"][1]
    # the frames of each start repeated 5 times: the interval over starts does not narrow
    rep = mod.paired([x for x in labels for _ in range(5)], [x for x in noisy for _ in range(5)],
                     [x for x in better for _ in range(5)], [s for s in starts for _ in range(5)])
    width = r["delta_ci"][1] - r["delta_ci"][0]
    assert rep["delta_ci"][1] - rep["delta_ci"][0] == pytest.approx(width, rel=0.35)
    assert mod.paired(labels, noisy, better, None)["ci_over"] == "graphs"


def _resampled_spec(real):
    """``beyond_specs.spec`` with the training condition sampled differently (disp_max 1e-3)."""
    import dataclasses

    def changed(study, scale="full"):
        sp = dict(real(study, scale))
        sp["train"] = dataclasses.replace(sp["train"], sim={**sp["train"].sim, "disp_max": 1e-3})
        return sp

    return changed


def test_changed_sampling_of_a_spec_condition_reruns_the_job(tmp_path, monkeypatch):
    """The job hash covers the cache keys of the data a job reads: another time-step rule for
    the noise study's training condition gives every noise job a new hash (it runs again),
    while an unchanged spec gives the same hashes."""
    from fcn_gnn import beyond_specs

    def hashes():
        return {j["key"]: j["hash"] for j in beyond.study_jobs("noise", "smoke", tmp_path, tmp_path)}

    before = hashes()
    assert hashes() == before
    real = beyond_specs.spec
    changed = _resampled_spec(real)
    monkeypatch.setattr(beyond_specs, "spec", changed)
    after = hashes()
    assert after.keys() == before.keys()
    assert all(after[k] != before[k] for k in before)


def test_pair_job_hashes_do_not_depend_on_how_the_results_path_is_spelled(tmp_path,
                                                                         monkeypatch):
    """The node model's path enters the edge and sliding jobs' hash relative to the
    repository: the results folder given relative or absolute gives the same hashes (before,
    an absolute path made a finished job run again from another checkout)."""
    monkeypatch.chdir(tmp_path)

    def hashes(s, out):
        return {j["key"]: j["hash"] for j in beyond.study_jobs(s, "smoke", out, tmp_path)}

    for s in ("edges", "sliding"):
        rel = hashes(s, Path("r") / s)
        assert rel == hashes(s, tmp_path / "r" / s) and len(rel) == 3
        other = hashes(s, tmp_path / "q" / s)  # other node models: other jobs
        assert other.keys() == rel.keys() and all(other[k] != rel[k] for k in rel)


def test_job_hashes_leave_the_cache_path_out(tmp_path, monkeypatch):
    """Moving the cache ($FCN_CACHE, data.cache_dir) reruns nothing: the hash leaves it out,
    the legacy hash (records made before) keeps it."""
    def jobs(cache):
        monkeypatch.setenv("FCN_CACHE", cache)
        return {j["key"]: (j["hash"], j["legacy_hash"], j["cfg"]["data"]["cache_dir"])
                for j in beyond.study_jobs("noise", "smoke", tmp_path / "noise", tmp_path)}

    a, b = jobs("/somewhere/cache"), jobs("/elsewhere/cache")
    assert {k: v[2] for k, v in a.items()} != {k: v[2] for k, v in b.items()}
    assert {k: v[0] for k, v in a.items()} == {k: v[0] for k, v in b.items()}
    assert all(a[k][1] != b[k][1] and a[k][0] != a[k][1] for k in a)


def test_rehash_script_restamps_legacy_records(smoke, tmp_path, monkeypatch, load_script):
    """scripts/maintenance/rehash_records.py turns records stamped with the legacy hash (rows, model
    metas, and the checksums of the model.json files that change) back into finished jobs
    under the new hash, wherever the cache lies."""
    import shutil

    from fcn_common.fileio import sha256_file
    from fcn_gnn.jobs import config_hashes

    results, cache, _ = smoke
    out = tmp_path / "results"
    for s in ("noise", "edges"):
        shutil.copytree(results / s, out / s)
    monkeypatch.setenv("FCN_CACHE", str(cache))
    jobs = beyond.study_jobs("noise", "smoke", out / "noise", cache)
    assert all(beyond.job_finished(j) for j in jobs)
    for j in jobs:  # what a record of the legacy hashing looks like
        rows, mj = Path(j["rows_path"]), Path(j["model_dir"]) / "model.json"
        rec, doc = json.loads(rows.read_text()), json.loads(mj.read_text())
        rec["config_hash"] = j["legacy_hash"]
        doc["meta"]["config_hash"] = config_hashes(j["cfg"])[1]
        mj.write_text(json.dumps(doc, indent=2) + "\n")
        rec["model_json_sha256"] = sha256_file(mj)
        rows.write_text(json.dumps(rec))
    mix = next(Path(j["model_dir"]) for j in jobs if j["level"] == "mix") / "model.json"
    for rows in (out / "edges" / "rows").glob("*.json"):  # edges name the mixture model
        rec = json.loads(rows.read_text())
        if "noise0" not in rows.stem or rows.stem == "edges_noise0":
            continue
        rec["model_json_sha256"] = sha256_file(mix)
        rows.write_text(json.dumps(rec))
    monkeypatch.setenv("FCN_CACHE", "/another/cache")  # the legacy hashes no longer match
    assert not any(beyond.job_finished(j) for j in beyond.study_jobs("noise", "smoke", out / "noise",
                                                          cache))
    monkeypatch.setenv("FCN_CACHE", str(cache))
    mod = load_script("maintenance/rehash_records")
    assert mod.main(["--results", str(out), "--scale", "smoke"]) == 0
    monkeypatch.setenv("FCN_CACHE", "/another/cache")
    moved = beyond.study_jobs("noise", "smoke", out / "noise", cache)
    assert all(beyond.job_finished(j) for j in moved)
    for j in moved:
        meta = json.loads((Path(j["model_dir"]) / "model.json").read_text())["meta"]
        assert meta["config_hash"] == config_hashes(j["cfg"])[0]
    for rows in (out / "edges" / "rows").glob("edges_noise0.*.json"):
        assert json.loads(rows.read_text())["model_json_sha256"] == sha256_file(mix)


def test_more_noise_draws_rerun_the_noise_and_edge_jobs(tmp_path, monkeypatch):
    """The number of noise draws per training frame is part of the noise and edge jobs' hash
    and of the noise models' data key, so a finished model made from fewer draws is neither
    counted done nor reused."""
    from fcn_gnn import beyond_specs

    real = beyond_specs.spec

    def hashes():
        return {j["key"]: j["hash"] for s in ("noise", "edges")
                for j in beyond.study_jobs(s, "smoke", tmp_path, tmp_path)}

    before, key_before = hashes(), beyond_jobs.noise_data_key(real("noise", "smoke"))
    monkeypatch.setattr(beyond_specs, "spec",
                        lambda study, scale="full": {**real(study, scale), "draws": 3})
    after = hashes()
    assert after.keys() == before.keys() and all(after[k] != before[k] for k in before)
    key_after = beyond_jobs.noise_data_key(beyond_specs.spec("noise", "smoke"))
    assert key_after != key_before and "draws=3" in key_after


@pytest.mark.parametrize("study", ["noise", "future"])
def test_reloaded_model_keeps_the_training_cost_of_the_sitting_that_trained_it(
        smoke, tmp_path, monkeypatch, study):
    """A job scored again (its record's intervals resampled graphs) reloads its model and
    carries the fit and training seconds its record held, so cost.json does not lose them to
    the reload time; the job's other phases are this sitting's own (none negative: the future
    job once took the carried training seconds off its graphs' time)."""
    import shutil

    import fcn_gnn.fit as fit_mod

    results, cache, _ = smoke
    out = tmp_path / "results"
    shutil.copytree(results / study, out / study)
    before = {}
    for rows in (out / study / "rows").glob("*.json"):
        rec = json.loads(rows.read_text())
        if rec["fit"].get("untrainable"):
            continue
        assert rec["cost"]["training_cpu_s"] > 0 and "reloaded" not in rec["fit"]
        rec["cost"]["training_cpu_s"] = 1e4  # more than any phase of a smoke job takes
        before[rows.stem] = rec
        rec["rows"] = [dict(r, ci_over="graphs") for r in rec["rows"]]
        rows.write_text(json.dumps(rec))

    def no_training(*a, **k):
        raise AssertionError("retrained a complete model")

    monkeypatch.setattr(fit_mod, "fit", no_training)
    res = beyond.run(study, "smoke", out, cache, jobs=1, console=False)
    assert before and set(before) <= set(res["ran"])
    cost = json.loads((out / study / "cost.json").read_text())
    for key, old in before.items():
        new = json.loads((out / study / "rows" / f"{key}.json").read_text())
        assert new["fit"] == {**old["fit"], "reloaded": True}
        for k in ("training_cpu_s", "training_wall_s"):
            assert new["cost"][k] == old["cost"][k] == cost["jobs"][key][k]
        assert all(v >= 0 for k, v in new["cost"].items() if k.endswith("_s")), new["cost"]


def test_resampled_training_data_retrain_the_model_and_rerun_its_users(smoke, tmp_path,
                                                                      monkeypatch):
    """A finished model folder is reused only with the config and the data it was trained on
    (meta config_hash, data_key): when the noise study's training condition is sampled
    differently its models are trained again, not reloaded, and the edge jobs that read a noise
    model run again because that model changed."""
    import shutil

    from fcn_gnn import beyond_specs

    results, cache, _ = smoke
    out = tmp_path / "results"
    for s in ("noise", "edges"):
        shutil.copytree(results / s, out / s)
    mdir = out / "noise" / "models"
    before = {p.parent.name: json.loads(p.read_text()) for p in mdir.glob("*/model.json")}
    assert before and all(m["meta"]["data_key"] for m in before.values())
    real = beyond_specs.spec
    changed = _resampled_spec(real)
    monkeypatch.setattr(beyond_specs, "spec", changed)
    res = beyond.run("noise", "smoke", out, cache, jobs=1, console=False)
    assert sorted(res["ran"]) == sorted(before)
    for name, old in before.items():
        new = json.loads((mdir / name / "model.json").read_text())
        assert new["meta"]["data_key"] != old["meta"]["data_key"]
        assert new["meta"]["data_key"] == beyond_jobs.noise_data_key(changed("noise", "smoke"))
        # trained again on the other data, not reloaded and saved again: other weights
        assert new["weights"]["sha256"] != old["weights"]["sha256"]
    monkeypatch.setattr(beyond_specs, "spec", real)
    # the edge jobs read the noise models, which changed: they run again
    again = beyond.run("edges", "smoke", out, cache, jobs=1, console=False)
    assert again["ran"] and not again["skipped"]


def test_job_records_name_the_jammed_rule_so_a_jammed_row_does_not_rerun_the_job(smoke,
                                                                                tmp_path):
    """Every record carries ``rule_version``: a record with a jammed row and no version reads
    as one of the old half-jammed rule, so its job ran again on every call (the future
    study's phi = 0.80, sigma/sigma0 = 100 tests at 2e-3 arrest)."""
    import shutil

    from fcn_gnn.jobs import RULE_VERSION

    results, cache, _ = smoke
    for s in ("noise", "edges", "sliding", "future", "size"):
        for p in (results / s / "rows").glob("*.json"):
            assert json.loads(p.read_text())["rule_version"] == RULE_VERSION, p
    out = tmp_path / "results"
    shutil.copytree(results / "future", out / "future")
    for p in (out / "future" / "rows").glob("*.json"):  # a jammed test row in every record
        rec = json.loads(p.read_text())
        rec["rows"].append(dict(rec["rows"][0], jammed=True, accuracy=None, mcc=None))
        p.write_text(json.dumps(rec))
    assert beyond.run("future", "smoke", out, cache, jobs=1, console=False)["ran"] == []


def test_model_trained_on_other_frames_of_the_same_key_is_trained_again_once(smoke, tmp_path,
                                                                           monkeypatch):
    """The cache key names the data, but a condition sampled again (the cache lost) may give
    other frames under it (near jamming a start arrests at another strain): a job scored again
    whose model's training set had another size than the split gives now trains the model
    again instead of reloading it with rows naming a training set it never saw, and the next
    run counts the job finished (it scored the reloaded model again on every run)."""
    import shutil

    results, cache, _ = smoke
    out = tmp_path / "results"
    shutil.copytree(results / "future", out / "future")
    mdir = out / "future" / "models"
    before = {p.parent.name: json.loads(p.read_text())["weights"]["sha256"]
              for p in mdir.glob("*/model.json")}
    assert before
    real = beyond_jobs.load_condition

    def one_start_fewer(cond, cache_dir, *a, **kw):
        g, jammed = real(cond, cache_dir, *a, **kw)
        if cond.role == "train" and g:
            last = max(int(x.seed.item()) for x in g)
            g = [x for x in g if int(x.seed.item()) != last]
        return g, jammed

    monkeypatch.setattr(beyond_jobs, "load_condition", one_start_fewer)
    for p in (out / "future" / "rows").glob("*.json"):  # scored again (intervals over graphs)
        rec = json.loads(p.read_text())
        p.write_text(json.dumps({**rec, "rows": [dict(r, ci_over="graphs") for r in rec["rows"]]}))
    res = beyond.run("future", "smoke", out, cache, jobs=1, console=False)
    assert set(before) <= set(res["ran"])
    for name, sha in before.items():
        new = json.loads((mdir / name / "model.json").read_text())
        assert new["weights"]["sha256"] != sha  # trained again on the smaller set
        rows = json.loads((out / "future" / "rows" / f"{name}.json").read_text())
        assert {r["n_train_graphs"] for r in rows["rows"] if r["model"] == "deepgcn"} == {
            new["meta"]["n_train_graphs"]}
    assert beyond.run("future", "smoke", out, cache, jobs=1, console=False)["ran"] == []


def test_future_job_whose_training_starts_all_jam_is_reported_untrainable(smoke, tmp_path,
                                                                         monkeypatch):
    """A future-strain training condition without two frames k apart in any start (every start
    shear-jammed early) gets no model and no fitted baseline; persistence, which needs no
    training, is evaluated on the tests, and a rerun counts the job as done."""
    results, cache, _ = smoke
    jobs = beyond.study_jobs("future", "smoke", tmp_path, cache)
    job = jobs[0]
    real = beyond_jobs.load_condition

    def no_training_frames(cond, cache_dir, *a, **kw):
        if cond.name == job["train"].name:
            return [], True
        return real(cond, cache_dir, *a, **kw)

    monkeypatch.setattr(beyond_jobs, "load_condition", no_training_frames)
    rec = beyond_jobs._job_future(job)
    assert rec["fit"] == {"untrainable": True}
    assert rec["rows"] and {r["model"] for r in rec["rows"]} == {"persistence"}
    assert all(r["accuracy"] is not None or r["jammed"] for r in rec["rows"])
    assert any(r["accuracy"] is not None for r in rec["rows"])  # the smoke tests flow
    assert all(r["n_train_graphs"] == 0 for r in rec["rows"])
    rec.update({"config_hash": job["hash"]})
    from pathlib import Path

    Path(job["rows_path"]).parent.mkdir(parents=True, exist_ok=True)
    Path(job["rows_path"]).write_text(json.dumps(rec))
    assert beyond.job_finished(job)


def test_committed_half_turn_table_is_rendered_from_its_json():
    """docs/beyond.md's half-turn table comes from results/noise/half_turn.json (the package
    renders it; scripts/results/noise_half_turn.py writes the JSON and the same table)."""
    from fcn_gnn.beyond_report import half_turn_markdown

    d = Path(__file__).resolve().parents[1] / "results" / "noise"
    assert half_turn_markdown(json.loads((d / "half_turn.json").read_text())) == (
        d / "half_turn.md").read_text()


def test_committed_records_carry_the_hashes_of_todays_jobs():
    """Every committed job of the studies beyond the paper (results/noise, edges, sliding,
    future, size) is the job the code defines today: its record holds the job's hash (or the
    legacy one), so the job counts as finished unless a newer rule asks for it to be scored
    again.  The arrested test conditions added to phi_sigma (sampler mode arrest) are none of
    these studies' tests."""
    from fcn_gnn.beyond_specs import sampled_conditions
    from fcn_gnn.studies import is_arrested

    root = Path(__file__).resolve().parents[1] / "results"
    for s in beyond.STUDY_NAMES:
        assert not any(is_arrested(c.sampling) for c in sampled_conditions(
            "noise" if s in ("edges", "sliding") else s))
        for j in beyond.study_jobs(s, "full", root / s, root / "no-cache"):
            rec = json.loads(Path(j["rows_path"]).read_text())
            assert rec["config_hash"] in (j["hash"], j["legacy_hash"]), (s, j["key"])


def test_a_condition_enters_the_job_hash_by_its_fields():
    """A condition in a job's arguments enters the hash as the text of its fields, the fields
    added to Condition later (noise_sigma, param, value) only when they are not at their
    defaults: adding a field with a default moves no committed job's hash."""
    import dataclasses

    tr, te, _ = spec("future", "smoke")["by_stress"][10.0][0.01]
    text = beyond._hash_text(tr)
    assert text.startswith("Condition(study=") and "noise_sigma" not in text
    assert beyond._hash_text(dataclasses.replace(tr, noise_sigma=0.01)) == text[:-1] + (
        ", noise_sigma=0.01)")
    assert beyond._hash_text(te) == "[" + ", ".join(beyond._hash_text(c) for c in te) + "]"
    assert beyond._hash_text(beyond.ROOT / "results" / "x") == "results/x"
    assert beyond._hash_text(3) == "3"
