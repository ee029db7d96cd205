"""The model folder (save_model / FCNPredictor.load) and ``python -m fcn_gnn.predict``."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from test_baselines import synthetic_frame, synthetic_graphs

from fcn_env import SimConfig
from fcn_gnn import FCNPredictor
from fcn_gnn.dataset import frame_to_data
from fcn_gnn.model import DeepGCN
from fcn_gnn.predict import ModelFolderError, load_positions, main, save_model

torch.set_num_threads(1)

GRAPH = dict(node_features="radius", edge_features="paper", max_gap=0.5,
             extra_edge_features=["overlap"], overlap_scale=1e-1)


def _model(encoder="gap_rbf", seed=0):
    """A small model with non-trivial weights and fitted standardisation."""
    torch.manual_seed(seed)
    m = DeepGCN(1, 6, hidden=16, edge_encoder=encoder, standardize=True, gap_scale=0.05,
                num_rbf=8, rbf_min=-3.0, rbf_max=3.0)
    graphs = synthetic_graphs(2, seed=seed, n=60)
    for g in graphs:
        g.edge_attr = torch.cat([g.edge_attr, g.edge_attr[:, :1]], 1)
    m.fit_scaler(graphs)
    with torch.no_grad():
        for p in m.parameters():
            p.add_(0.3 * torch.randn_like(p))
        # centre the logits so that both labels occur
        m.eval()
        g = graphs[0]
        m.head.bias -= m(g.x, g.edge_index, g.edge_attr).median()
    return m


def _frame(seed=1, n=60):
    return synthetic_frame(np.random.default_rng(seed), n=n, phi=0.6)


@pytest.mark.parametrize("encoder", ["linear", "gap_rbf"])
def test_round_trip_matches_the_in_memory_model(tmp_path, encoder):
    m = _model(encoder)
    save_model(tmp_path / "m", m, graph_kwargs={**GRAPH, "noise_seed": 3, "progress": False},
               meta={"train": {"phi": 0.7}})
    doc = json.loads((tmp_path / "m/model.json").read_text())
    assert doc["format_version"] == 1 and doc["model_kwargs"]["edge_encoder"] == encoder
    assert doc["graph_kwargs"] == GRAPH  # training-only keys dropped, all keys explicit
    assert doc["meta"] == {"train": {"phi": 0.7}}
    pred = FCNPredictor.load(tmp_path / "m")
    assert pred.meta == {"train": {"phi": 0.7}}
    fr = _frame()
    # the graph the predictor builds is the training graph of frame_to_data
    g = frame_to_data(fr, SimConfig(n_particles=60), **{k: v for k, v in GRAPH.items()
                                                         if k != "extra_edge_features"},
                      extra_edge_features=tuple(GRAPH["extra_edge_features"]))
    x, ei, ea = pred.inputs(fr.positions, fr.radii, fr.box, fr.shift)
    assert torch.equal(x, g.x) and torch.equal(ei, g.edge_index) and torch.equal(ea, g.edge_attr)
    with torch.no_grad():
        want = torch.sigmoid(m(g.x, g.edge_index, g.edge_attr)).double().numpy()
    got = pred.predict_proba(fr.positions, fr.radii, fr.box, shift=fr.shift)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)
    labels = pred.predict(fr.positions, fr.radii, fr.box, shift=fr.shift)
    assert labels.dtype == bool and labels.shape == (60,)
    np.testing.assert_array_equal(labels, want > 0.5)
    assert 0 < labels.sum() < 60  # the weights are not trivial
    # batched inference of prebuilt graphs agrees with one at a time
    fr2 = _frame(seed=2)
    g2 = frame_to_data(fr2, SimConfig(n_particles=60), **{k: v for k, v in GRAPH.items()
                                                           if k != "extra_edge_features"},
                       extra_edge_features=("overlap",))
    batched = pred.predict_graphs([g, g2], batch_size=2)
    np.testing.assert_array_equal(batched[0], labels)
    np.testing.assert_array_equal(
        batched[1], pred.predict(fr2.positions, fr2.radii, fr2.box, shift=fr2.shift))


def test_save_model_checks_its_inputs(tmp_path):
    m = _model()
    with pytest.raises(ModelFolderError, match="6 edge features.*build 1 / 5"):
        save_model(tmp_path / "a", m, graph_kwargs={"edge_features": "paper"}, meta={})
    with pytest.raises(ModelFolderError, match="unknown graph_kwargs key.*'bogus'"):
        save_model(tmp_path / "b", m, graph_kwargs={**GRAPH, "bogus": 1}, meta={})
    with pytest.raises(ModelFolderError, match="edge_features='paper\\+foo' is invalid"):
        save_model(tmp_path / "c", m, graph_kwargs={**GRAPH, "edge_features": "paper+foo"},
                   meta={})
    with pytest.raises(TypeError, match="JSON"):
        save_model(tmp_path / "d", m, graph_kwargs=GRAPH, meta={"x": object()})


def test_the_input_spec_is_what_the_folder_stores_and_the_predictor_uses(tmp_path):
    from fcn_gnn.graphs import InputSpec
    from fcn_gnn.model_folder import load_model

    m = _model()
    spec = InputSpec(**GRAPH)
    save_model(tmp_path / "s", m, graph_kwargs=spec, meta={})
    save_model(tmp_path / "d", m, graph_kwargs=GRAPH, meta={})
    # the same model.json (weights digest included) from the spec or from its dict
    a, b = (json.loads((tmp_path / d / "model.json").read_text()) for d in ("s", "d"))
    a.pop("created_utc"), b.pop("created_utc")
    assert a == b and a["graph_kwargs"] == GRAPH
    model, got, meta = load_model(tmp_path / "s")
    assert got == spec and meta == {}
    pred = FCNPredictor.load(tmp_path / "s")
    assert pred.spec == spec and pred.graph_kwargs == GRAPH
    direct = FCNPredictor(model, spec)
    fr = _frame()
    np.testing.assert_array_equal(direct.logits(fr.positions, fr.radii, fr.box, fr.shift),
                                  pred.logits(fr.positions, fr.radii, fr.box, fr.shift))
    with pytest.raises(ModelFolderError, match=r"FCNPredictor: graph_kwargs\.max_gap=0 is invalid"):
        FCNPredictor(model, {**GRAPH, "max_gap": 0})


def _positions_file(path, frames):
    if len(frames) == 1:
        fr = frames[0]
        np.savez(path, positions=fr.positions, radii=fr.radii, box=fr.box, shift=fr.shift)
    else:
        np.savez(path, positions=np.stack([f.positions for f in frames]),
                 radii=frames[0].radii, box=frames[0].box,
                 shift=np.array([f.shift for f in frames]))


def test_cli_labels_a_positions_file(tmp_path):
    m = _model()
    save_model(tmp_path / "m", m, graph_kwargs=GRAPH, meta={})
    pred = FCNPredictor.load(tmp_path / "m")
    fr = _frame()
    _positions_file(tmp_path / "conf.npz", [fr])
    r = subprocess.run([sys.executable, "-m", "fcn_gnn.predict", str(tmp_path / "m"),
                        str(tmp_path / "conf.npz")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    with np.load(tmp_path / "conf.fcn.npz") as z:
        np.testing.assert_array_equal(z["labels"], pred.predict(fr.positions, fr.radii, fr.box,
                                                                shift=fr.shift))
        np.testing.assert_allclose(z["probabilities"], pred.predict_proba(
            fr.positions, fr.radii, fr.box, shift=fr.shift), rtol=1e-6)
    # stacked configurations and an .h5 output, in-process
    fr2 = _frame(seed=5)
    _positions_file(tmp_path / "two.npz", [fr, fr2])
    assert main([str(tmp_path / "m"), str(tmp_path / "two.npz"), "--out",
                 str(tmp_path / "two_out.h5")]) == 0
    import h5py

    with h5py.File(tmp_path / "two_out.h5", "r") as f:
        lab = f["labels"][()]
    assert lab.shape == (2, 60)
    np.testing.assert_array_equal(lab[1], pred.predict(fr2.positions, fr2.radii, fr2.box,
                                                       shift=fr2.shift))
    assert main([str(tmp_path / "m"), str(tmp_path / "two.npz"), "--out",
                 str(tmp_path / "sym.npz"), "--symmetrize"]) == 0
    with np.load(tmp_path / "sym.npz") as z:
        np.testing.assert_allclose(
            z["probabilities"][1], pred.predict_proba(fr2.positions, fr2.radii, fr2.box,
                                                      shift=fr2.shift, symmetrize=True),
            rtol=1e-5)
    # a file without radii: a clear error and exit status 2
    np.savez(tmp_path / "bad.npz", positions=fr.positions, box=fr.box)
    assert main([str(tmp_path / "m"), str(tmp_path / "bad.npz")]) == 2
    with pytest.raises(ValueError, match="missing array 'radii'"):
        load_positions(tmp_path / "bad.npz")


def test_corrupt_weights_give_a_clear_error(tmp_path):
    save_model(tmp_path / "m", _model(), graph_kwargs=GRAPH, meta={})
    w = tmp_path / "m/weights.pt"
    data = bytearray(w.read_bytes())
    data[len(data) // 2] ^= 0xFF
    w.write_bytes(bytes(data))
    with pytest.raises(ModelFolderError, match=r"weights\.pt: corrupt or replaced.*SHA-256"):
        FCNPredictor.load(tmp_path / "m")
    # garbage whose checksum was recorded: torch.load fails, named as such
    w.write_bytes(b"not a torch file")
    doc = json.loads((tmp_path / "m/model.json").read_text())
    import hashlib

    doc["weights"]["sha256"] = hashlib.sha256(b"not a torch file").hexdigest()
    (tmp_path / "m/model.json").write_text(json.dumps(doc))
    from fcn_gnn.predict import write_checksums

    write_checksums(tmp_path / "m")  # as if saved so: the torch.load step is what fails
    with pytest.raises(ModelFolderError, match=r"weights\.pt: not a readable weights file"):
        FCNPredictor.load(tmp_path / "m")
    # a pickle of an arbitrary object is refused (weights_only=True), not executed
    torch.save({"model": _Evil()}, w)
    doc["weights"]["sha256"] = hashlib.sha256(w.read_bytes()).hexdigest()
    (tmp_path / "m/model.json").write_text(json.dumps(doc))
    write_checksums(tmp_path / "m")
    with pytest.raises(ModelFolderError, match=r"weights\.pt: not a readable weights file"):
        FCNPredictor.load(tmp_path / "m")
    assert not _Evil.called
    w.unlink()
    with pytest.raises(ModelFolderError, match=r"weights\.pt: missing"):
        FCNPredictor.load(tmp_path / "m")


class _Evil:
    called = False

    def __reduce__(self):
        return (_Evil._hit, ())

    @staticmethod
    def _hit():  # pragma: no cover - must never run
        _Evil.called = True
        return None


def test_unknown_format_version_and_missing_files(tmp_path):
    save_model(tmp_path / "m", _model(), graph_kwargs=GRAPH, meta={})
    j = tmp_path / "m/model.json"
    doc = json.loads(j.read_text())
    doc["format_version"] = 99
    j.write_text(json.dumps(doc))
    with pytest.raises(ModelFolderError, match=r"model\.json: format_version=99 is not supported"):
        FCNPredictor.load(tmp_path / "m")
    j.write_text("{not json")
    with pytest.raises(ModelFolderError, match=r"model\.json: not valid JSON"):
        FCNPredictor.load(tmp_path / "m")
    j.unlink()
    with pytest.raises(ModelFolderError, match=r"model\.json: missing"):
        FCNPredictor.load(tmp_path / "m")
    with pytest.raises(ModelFolderError, match="no such model folder"):
        FCNPredictor.load(tmp_path / "nowhere")


def test_symmetrize_averages_the_half_turned_configuration(tmp_path):
    """``symmetrize=True`` is the mean of the logits of the configuration and of its
    half-turn (a consistency check: it is built that way), so it is the same for both; the
    plain model is not half-turn invariant, and the batched path agrees with one at a time."""
    from fcn_env.geometry import half_turn

    save_model(tmp_path / "m", _model(), graph_kwargs=GRAPH, meta={})
    pred = FCNPredictor.load(tmp_path / "m")
    fr = _frame(seed=3)
    args = (fr.radii, fr.box, fr.shift)
    turned = half_turn(fr.positions, fr.box, fr.shift)
    plain, plain_t = pred.logits(fr.positions, *args), pred.logits(turned, *args)
    assert np.abs(plain - plain_t).max() > 1e-3  # signed edge features: not invariant
    sym = pred.logits(fr.positions, *args, symmetrize=True)
    np.testing.assert_allclose(sym, 0.5 * (plain + plain_t), rtol=1e-12)
    np.testing.assert_allclose(pred.logits(turned, *args, symmetrize=True), sym, atol=1e-5)
    np.testing.assert_array_equal(pred.predict(fr.positions, *args, symmetrize=True), sym > 0)
    g = frame_to_data(fr, SimConfig(n_particles=60), **{k: v for k, v in GRAPH.items()
                                                        if k != "extra_edge_features"},
                      extra_edge_features=tuple(GRAPH["extra_edge_features"]))
    got = pred.logits_graphs([g, g], symmetrize=True)
    np.testing.assert_allclose(got[1], sym, atol=1e-5)
    g.pos = None
    with pytest.raises(ValueError, match="graph 0 has no \\['pos'\\]"):
        pred.logits_graphs([g], symmetrize=True)


# ---------------------------------------------------------------- positions in any image
#: offsets of the whole configuration in units of the box: +-L/2 and +-L in x and y
_OFFSETS = [(0.5, 0.0), (-0.5, 0.0), (0.0, 0.5), (0.0, -0.5), (1.0, 0.0), (-1.0, 0.0),
            (0.0, 1.0), (0.0, -1.0)]


def _lattice_moved(fr, rng):
    """The frame's positions with each particle in its own Lees-Edwards periodic image."""
    k = rng.integers(-2, 3, size=(len(fr.positions), 2))
    return fr.positions + np.stack([k[:, 0] * fr.box[0] + k[:, 1] * fr.shift,
                                    k[:, 1] * fr.box[1]], axis=1)


def _edge_set(ei):
    return {tuple(e) for e in ei.T.tolist()}


def test_predictor_and_cli_label_positions_outside_the_box(tmp_path):
    """Box-centred coordinates (shifted by +-L/2) or positions one box away, in x and in y,
    with a Lees-Edwards shift: the predictor builds the brute-force graph of the configuration
    and gives the probabilities of the positions in the box; so does the command line."""
    from fcn_env.graph import pairs_reference

    save_model(tmp_path / "m", _model(), graph_kwargs=GRAPH, meta={})
    pred = FCNPredictor.load(tmp_path / "m")
    fr = _frame(seed=4)
    assert fr.shift != 0
    want = pred.predict_proba(fr.positions, fr.radii, fr.box, shift=fr.shift)
    ref = pairs_reference(fr.positions, fr.radii, fr.box, fr.shift, GRAPH["max_gap"])[0]
    ref_edges = {tuple(p) for p in ref.tolist()} | {tuple(p[::-1]) for p in ref.tolist()}
    assert len(ref) > 40
    moved = [fr.positions + np.array(o) * fr.box for o in _OFFSETS]
    moved.append(_lattice_moved(fr, np.random.default_rng(0)))
    for pos in moved:
        _, ei, _ = pred.inputs(pos, fr.radii, fr.box, fr.shift)
        assert _edge_set(ei) == ref_edges
        np.testing.assert_allclose(pred.predict_proba(pos, fr.radii, fr.box, shift=fr.shift),
                                   want, rtol=1e-5, atol=1e-6)
    np.savez(tmp_path / "moved.npz", positions=np.stack(moved), radii=fr.radii, box=fr.box,
             shift=fr.shift)
    assert main([str(tmp_path / "m"), str(tmp_path / "moved.npz"), "--out",
                 str(tmp_path / "out.npz")]) == 0
    with np.load(tmp_path / "out.npz") as z:
        for k in range(len(moved)):
            np.testing.assert_allclose(z["probabilities"][k], want, rtol=1e-5, atol=1e-6)
            np.testing.assert_array_equal(z["labels"][k], want > 0.5)


# ---------------------------------------------------------------- the folder's checksums
def test_an_edited_model_json_is_refused(tmp_path):
    """Every file of the folder is covered: a changed graph_kwargs.max_gap (which changes the
    predictions) is refused naming model.json; so are a missing or damaged checksums.json."""
    save_model(tmp_path / "m", _model(), graph_kwargs=GRAPH, meta={})
    j, c = tmp_path / "m/model.json", tmp_path / "m/checksums.json"
    doc = json.loads(j.read_text())
    doc["graph_kwargs"]["max_gap"] = 0.3
    j.write_text(json.dumps(doc, indent=2) + "\n")
    with pytest.raises(ModelFolderError, match=r"model\.json: corrupt or replaced \(edited "
                                               r"since it was saved\?\).*checksums\.json"):
        FCNPredictor.load(tmp_path / "m")
    rec = json.loads(c.read_text())
    del rec["files"]["model.json"]
    for damage, message in ((lambda: c.write_text(json.dumps(rec)),
                             r"checksums\.json: does not cover model\.json"),
                            (lambda: c.write_text("{"), r"checksums\.json: not valid JSON"),
                            (c.unlink, r"checksums\.json: missing.*"
                                       r"scripts/maintenance/stamp_model_folders\.py")):
        damage()
        with pytest.raises(ModelFolderError, match=message):
            FCNPredictor.load(tmp_path / "m")


def test_committed_model_folders_carry_checksums_and_load():
    """Every model folder committed under results/ has a checksums.json covering model.json
    and its weights, and they match (one folder per study is loaded in full: ~0.1 s each)."""
    from pathlib import Path

    from fcn_gnn.predict import CHECKSUMS, verify_checksums

    root = Path(__file__).resolve().parents[1] / "results"
    folders = sorted(p.parent for p in root.rglob("model.json"))
    # 49 since 2026-12-18: the two phi = 0.80, sigma/sigma0 = 50 models of the old 2e-3 sampling
    # were removed when every start of its converged-step resampling arrested (no model)
    assert len(folders) >= 49
    loaded = {}
    for d in folders:
        assert (d / CHECKSUMS).is_file(), d
        verify_checksums(d)
        study = d.relative_to(root).parts[0]
        if study not in loaded:
            loaded[study] = FCNPredictor.load(d)
    assert len(loaded) >= 5


def test_weights_that_give_nan_raise(tmp_path):
    """Finite weights that overflow to NaN logits raise instead of labelling every particle
    False; NaN weights are refused when saved and when loaded."""
    m = _model()
    with torch.no_grad():
        for p in m.parameters():
            p.mul_(1e30)
    save_model(tmp_path / "m", m, graph_kwargs=GRAPH, meta={})
    pred = FCNPredictor.load(tmp_path / "m")
    fr = _frame()
    for f in (pred.predict, pred.predict_proba):
        with pytest.raises(ModelFolderError, match=r"non-finite logit.*NaN/inf.*no labels"):
            f(fr.positions, fr.radii, fr.box, shift=fr.shift)
    g = frame_to_data(fr, SimConfig(n_particles=60), **{k: v for k, v in GRAPH.items()
                                                        if k != "extra_edge_features"},
                      extra_edge_features=("overlap",))
    with pytest.raises(ModelFolderError, match=r"non-finite logit.*graph 0"):
        pred.predict_graphs([g])
    _positions_file(tmp_path / "conf.npz", [fr])
    assert main([str(tmp_path / "m"), str(tmp_path / "conf.npz")]) == 2
    assert not (tmp_path / "conf.fcn.npz").exists()
    nan = _model()
    with torch.no_grad():
        nan.head.bias.fill_(float("nan"))
    with pytest.raises(ModelFolderError, match=r"weights hold NaN/inf \(tensor 'head\.bias'"):
        save_model(tmp_path / "n", nan, graph_kwargs=GRAPH, meta={})
    assert not (tmp_path / "n").exists()
    # a folder whose weights file holds NaN (checksums recorded as if saved so)
    import hashlib

    from fcn_gnn.predict import write_checksums

    w = tmp_path / "m/weights.pt"
    torch.save({k: v.clone() for k, v in nan.state_dict().items()}, w)
    doc = json.loads((tmp_path / "m/model.json").read_text())
    doc["weights"]["sha256"] = hashlib.sha256(w.read_bytes()).hexdigest()
    (tmp_path / "m/model.json").write_text(json.dumps(doc))
    write_checksums(tmp_path / "m")
    with pytest.raises(ModelFolderError, match=r"weights\.pt: the weights hold NaN/inf"):
        FCNPredictor.load(tmp_path / "m")


# ---------------------------------------------------------------- command-line input checks
def test_cli_refuses_to_overwrite_its_input(tmp_path, monkeypatch):
    save_model(tmp_path / "m", _model(), graph_kwargs=GRAPH, meta={})
    _positions_file(tmp_path / "x.npz", [_frame()])
    before = (tmp_path / "x.npz").read_bytes()
    (tmp_path / "link.npz").symlink_to(tmp_path / "x.npz")
    monkeypatch.chdir(tmp_path)
    for out in ("x.npz", str(tmp_path / "x.npz"), "./sub/../x.npz", "link.npz",
                str(tmp_path / "m/model.json")):
        (tmp_path / "sub").mkdir(exist_ok=True)
        assert main([str(tmp_path / "m"), "x.npz", "--out", out]) == 2
        assert (tmp_path / "x.npz").read_bytes() == before
    assert main([str(tmp_path / "m"), "link.npz", "--out", "x.npz"]) == 2
    assert (tmp_path / "x.npz").read_bytes() == before
    assert FCNPredictor.load(tmp_path / "m") is not None
    assert main([str(tmp_path / "m"), "x.npz", "--out", "labels.npz"]) == 0


@pytest.fixture
def folder(tmp_path):
    """``(model folder, predictor, frame)`` of a small saved model."""
    save_model(tmp_path / "m", _model(), graph_kwargs=GRAPH, meta={})
    return tmp_path / "m", FCNPredictor.load(tmp_path / "m"), _frame()


def test_no_particle_is_refused(folder, tmp_path):
    _, pred, fr = folder
    with pytest.raises(ValueError, match=r"0 particles.*at least one particle"):
        pred.predict(np.zeros((0, 2)), np.zeros(0), fr.box)
    np.savez(tmp_path / "empty.npz", positions=np.zeros((0, 2)), radii=np.zeros(0), box=fr.box)
    with pytest.raises(ValueError, match=r"empty\.npz: positions of shape \(0, 2\) hold no "
                                         "particle"):
        load_positions(tmp_path / "empty.npz")


def test_non_finite_shift_is_refused(folder, tmp_path):
    _, pred, fr = folder
    for s in (np.nan, np.inf):
        with pytest.raises(ValueError, match=r"shift=(nan|inf) is invalid: must be a finite"):
            pred.predict(fr.positions, fr.radii, fr.box, shift=s)
    np.savez(tmp_path / "inf.npz", positions=fr.positions, radii=fr.radii, box=fr.box,
             shift=np.inf)
    with pytest.raises(ValueError, match=r"inf\.npz: shift must be finite"):
        load_positions(tmp_path / "inf.npz")


def test_box_smaller_than_twice_the_cutoff_is_refused(folder):
    _, pred, fr = folder
    # the graph cut-off is 2 * 1.4 * (1 + 0.5/2) = 3.5
    with pytest.raises(ValueError, match=r"box 6 x 6 is smaller than twice the graph cut-off "
                                         r"2 \* 3\.5 = 7"):
        pred.predict(fr.positions[:3] % 6.0, fr.radii[-3:], (6.0, 6.0))


def test_h5_positions_group_is_refused(folder, tmp_path):
    import h5py

    _, _, fr = folder
    with h5py.File(tmp_path / "g.h5", "w") as f:
        f.create_group("positions")["xy"] = fr.positions
        f["radii"], f["box"] = fr.radii, fr.box
    with pytest.raises(ValueError, match=r"g\.h5: 'positions' is an HDF5 Group \(group\), not "
                                         "a dataset"):
        load_positions(tmp_path / "g.h5")


@pytest.mark.parametrize("name,what", [
    ("c.npz", r"not a \.npz file: it is text \(CSV\?\) starting with '"),
    ("c.h5", r"not a \.h5 file: it is text \(CSV\?\)"),
    ("c.npy", r"unsupported suffix '\.npy' \(the file is text \(CSV\?\)"),
    ("a.npz", r"not a \.npz file: it is a single NumPy array")])
def test_renamed_files_are_named_as_what_they_are(folder, tmp_path, name, what):
    _, _, fr = folder
    if name.startswith("c."):
        np.savetxt(tmp_path / name, fr.positions, delimiter=",")
    else:
        np.save(tmp_path / "a.npy", fr.positions)
        (tmp_path / "a.npy").rename(tmp_path / name)
    with pytest.raises(ValueError, match=what + r".*accepted: \.npz") as e:
        load_positions(tmp_path / name)
    assert "allow_pickle" not in str(e.value)


def test_cuda_device_without_cuda_is_a_message(folder, tmp_path, monkeypatch, capsys):
    mdir, _, fr = folder
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ValueError, match=r"device='cuda': CUDA is not available"):
        FCNPredictor.load(mdir, device="cuda")
    _positions_file(tmp_path / "x.npz", [fr])
    capsys.readouterr()
    assert main([str(mdir), str(tmp_path / "x.npz"), "--device", "cuda"]) == 2
    assert "CUDA is not available" in capsys.readouterr().err
    with pytest.raises(ValueError, match=r"device='gpu7' is not a torch device"):
        FCNPredictor.load(mdir, device="gpu7")
