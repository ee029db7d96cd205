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
    with pytest.raises(ModelFolderError, match=r"weights\.pt: not a readable weights file"):
        FCNPredictor.load(tmp_path / "m")
    # a pickle of an arbitrary object is refused (weights_only=True), not executed
    torch.save({"model": _Evil()}, w)
    doc["weights"]["sha256"] = hashlib.sha256(w.read_bytes()).hexdigest()
    (tmp_path / "m/model.json").write_text(json.dumps(doc))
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
