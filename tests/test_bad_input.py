"""Bad input (issue 7 §5): numpy scalars (simulator, model, sampler), boxes too small for the pair range, damaged
checkpoints.  Every refusal must name the parameter or file and say what is allowed."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from fcn_env import ConfigError, SimConfig, SimulationError, Simulator
from fcn_gnn.features import FeatureMLP
from fcn_gnn.model import DeepGCN
from fcn_gnn.sample.spec import SamplingSpec


# --------------------------------------------------------------------------- numpy scalars
def test_numpy_scalars_are_numbers():
    cfg = SimConfig(phi=np.float32(0.7), seed=np.int64(3), n_particles=np.int64(400),
                    stress=np.float64(10.0), refactor_iters=np.int32(5))
    assert cfg.phi == 0.7 and type(cfg.phi) is float  # the decimal the user wrote
    assert cfg.seed == 3 and type(cfg.seed) is int
    assert cfg.n_particles == 400 and type(cfg.n_particles) is int
    assert type(cfg.refactor_iters) is int
    json.dumps(cfg.to_dict())  # still serialisable (the sampler's cache key hashes it)
    assert cfg == SimConfig(phi=0.7, seed=3, n_particles=400, stress=10.0, refactor_iters=5)


@pytest.mark.parametrize("name,value", [("seed", True), ("seed", np.bool_(True)),
                                        ("n_particles", np.True_), ("phi", np.bool_(True)),
                                        ("seed", np.float64(3.0))])
def test_bools_and_non_integers_stay_refused(name, value):
    with pytest.raises(ConfigError, match=name):
        SimConfig(**{name: value})


def test_numpy_scalar_out_of_range_names_the_value():
    with pytest.raises(ConfigError, match=r"phi=0\.9 .*\(0, 0\.84\]"):
        SimConfig(phi=np.float32(0.9))


def test_numpy_scalars_are_numbers_for_the_model_and_the_sampler():
    """The learning side takes numpy scalars as the numbers they stand for and stores plain
    Python values (a model's hyperparameters and a sampling key are JSON)."""
    m = DeepGCN(np.int64(1), np.int32(5), hidden=np.int64(8), num_layers=np.int64(2),
                dropout=np.float32(0.1), t=np.float32(1.0), edge_encoder="gap_rbf",
                gap_scale=np.float32(1e-4), num_rbf=np.int64(4), rbf_min=np.float32(-8.0))
    hp = json.loads(json.dumps(m.hparams))  # serialisable: plain ints and floats
    assert hp["hidden"] == 8 and type(m.hparams["hidden"]) is int
    assert m.hparams["dropout"] == 0.1 and m.hparams["gap_scale"] == 1e-4  # the decimals written
    assert type(m.hparams["num_rbf"]) is int
    assert m.hparams == DeepGCN(1, 5, hidden=8, dropout=0.1, edge_encoder="gap_rbf",
                                num_rbf=4).hparams
    spec = SamplingSpec(mode="steady", n_frames=np.int64(2), rheology_interval=np.float32(0.01),
                        frame_interval=np.float64(0.05))
    assert spec == SamplingSpec(mode="steady", n_frames=2, rheology_interval=0.01,
                                frame_interval=0.05)
    assert type(spec.n_frames) is int and type(spec.rheology_interval) is float
    assert FeatureMLP("node", hidden=np.int64(16), max_epochs=np.int32(2)).hidden == 16


@pytest.mark.parametrize("build,match", [
    (lambda: DeepGCN(1, 5, hidden=np.True_), "hidden=np.True_"),
    (lambda: DeepGCN(1, 5, hidden=8.0), "hidden=8.0"),
    (lambda: DeepGCN(1, 5, edge_encoder="gap_rbf", gap_scale=np.float32("nan")), "gap_scale="),
    (lambda: DeepGCN(1, 5, edge_encoder="gap_rbf", r_index=np.int64(7)),
     r"r_index=np.int64\(7\) .*\[0, 5\)"),
    (lambda: SamplingSpec(mode="steady", n_frames=2, frame_interval=np.float32(-0.1)),
     r"frame_interval=.*> 0"),
    (lambda: SamplingSpec(mode="strains", n_frames=1, strains=[0.1, "x"]), "strains="),
])
def test_bad_numbers_of_the_learning_side_are_refused_by_name(build, match):
    with pytest.raises(ValueError, match=match):
        build()


# --------------------------------------------------------------------------- box size
def test_box_smaller_than_twice_the_pair_range_is_refused():
    with pytest.raises(ConfigError) as e:
        SimConfig(n_particles=2, phi=0.84)
    msg = str(e.value)
    assert "3.327 x 3.327" in msg and "7.8" in msg  # the box and the required size
    assert "more particles" in msg and "lower phi" in msg  # what to change
    # the same scene with more particles is fine
    SimConfig(n_particles=16, phi=0.84)


def test_given_box_too_small_is_refused():
    with pytest.raises(ConfigError, match=r"box 5 x 5 a is smaller than .* 5\.8"):
        Simulator.from_arrays(SimConfig(), [[1.0, 1.0], [3.0, 3.0]], [1.0, 1.0], (5.0, 5.0))
    # a large given box is fine even when the config's own packing would be too small
    sim = Simulator.from_arrays(SimConfig(), [[1.0, 1.0], [5.0, 5.0]], [1.0, 1.0], (20.0, 20.0))
    assert sim.config.n_particles == 2


# --------------------------------------------------------------------------- checkpoints
@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    sim = Simulator(SimConfig(n_particles=40, phi=0.74, stress=10.0, seed=1, mu_r=0.05))
    sim.advance(strain=0.01)
    path = tmp_path_factory.mktemp("ck") / "ck.h5"
    sim.save(path)
    return path


def _copy(src, dst):
    dst.write_bytes(src.read_bytes())
    return dst


def test_checkpoint_roundtrip(checkpoint):
    assert Simulator.load(checkpoint).steps > 0


def test_checkpoint_missing_dataset(checkpoint, tmp_path):
    p = _copy(checkpoint, tmp_path / "missing.h5")
    with h5py.File(p, "r+") as f:
        del f["pairlist/xi"]
    with pytest.raises(SimulationError, match=r"missing\.h5.*lacks \['pairlist/xi'\]"):
        Simulator.load(p)


def test_checkpoint_corrupt_byte(checkpoint, tmp_path):
    """Flip one byte inside the stored positions: the checksum catches it."""
    p = _copy(checkpoint, tmp_path / "flipped.h5")
    with h5py.File(p, "r") as f:
        offset = f["simulator/positions"].id.get_offset()
    raw = bytearray(p.read_bytes())
    raw[offset + 5] ^= 0xFF
    p.write_bytes(bytes(raw))
    with pytest.raises(SimulationError, match=r"flipped\.h5.*checksum mismatch"):
        Simulator.load(p)


def _stored_extents(path):
    """``[(first byte, end byte)]`` of the raw storage of every dataset of an HDF5 file."""
    out = []

    def visit(_, obj):
        if not isinstance(obj, h5py.Dataset):
            return
        if obj.chunks is None:
            off = obj.id.get_offset()
            if off is not None:  # None: compact (inside the object header) or not allocated
                out.append((off, off + obj.id.get_storage_size()))
        else:
            for c in range(obj.id.get_num_chunks()):
                info = obj.id.get_chunk_info(c)
                out.append((info.byte_offset, info.byte_offset + info.size))

    with h5py.File(path, "r") as f:
        f.visititems(visit)
    return out


def test_checkpoint_garbage_anywhere_is_refused_or_harmless(checkpoint, tmp_path):
    """Garbage (every byte inverted) in 13 blocks of 64 bytes spread over the file, metadata
    included.  A block that overlaps a stored array is refused with a SimulationError naming
    the file; any other block is refused too, or lies in space HDF5 left unused (zero bytes
    in the clean file, in its metadata blocks) and then the file loads to the same state, bit
    for bit.  (This test once zeroed the blocks instead: 3 of 13 were zeros already, so
    those files were not damaged at all.)"""
    raw = checkpoint.read_bytes()
    clean = Simulator.load(checkpoint).state_dict()
    stored = _stored_extents(checkpoint)
    refused, harmless, on_data = [], [], 0
    for k, start in enumerate(range(0, len(raw), max(len(raw) // 12, 1))):
        end = min(start + 64, len(raw))
        bad = bytearray(raw)
        bad[start:end] = bytes(b ^ 0xFF for b in raw[start:end])
        p = tmp_path / f"garbage{k}.h5"
        p.write_bytes(bytes(bad))
        hits_data = any(lo < end and start < hi for lo, hi in stored)
        on_data += hits_data
        try:
            sim = Simulator.load(p)
        except SimulationError as e:
            assert str(p) in str(e)
            refused.append(k)
            continue
        assert not hits_data, f"block {k} (bytes {start}-{end}) damages an array and loads"
        assert not any(raw[start:end]), f"block {k} loads though HDF5 had written there"
        np.testing.assert_equal(sim.state_dict(), clean)
        harmless.append(k)
    assert len(refused) + len(harmless) == 13 and on_data >= 8
    # measured: 12 refused (9 blocks on arrays), 1 harmless (11 and 2 with the layout of 845cc14)
    assert len(refused) >= on_data


def _rewrite(p, group, name, value):
    """Replace one dataset and make the checksum match, as a buggy writer would."""
    from fcn_env.checkpoint import state_checksum, stored_state

    with h5py.File(p, "r+") as f:
        del f[group][name]
        f[group].create_dataset(name, data=value)
        f.attrs["checksum"] = state_checksum(stored_state(f)[0])


@pytest.mark.parametrize("bad", [[0, 40], [-1, 3], [5, 5], [7, 2]])
def test_checkpoint_out_of_range_pairs(checkpoint, tmp_path, bad):
    p = _copy(checkpoint, tmp_path / "pairs.h5")
    with h5py.File(p, "r") as f:
        pairs = f["pairlist/pairs"][...]
    pairs[len(pairs) // 2] = bad
    _rewrite(p, "pairlist", "pairs", pairs)
    with pytest.raises(SimulationError, match=r"pairs\.h5.*0 <= i < j < N = 40"):
        Simulator.load(p)


def test_checkpoint_wrong_shape(checkpoint, tmp_path):
    p = _copy(checkpoint, tmp_path / "shape.h5")
    _rewrite(p, "pairlist", "xi", np.zeros((3, 2)))
    with pytest.raises(SimulationError, match=r"shape\.h5.*pairlist\.xi has shape \(3, 2\)"):
        Simulator.load(p)


def test_from_arrays_wraps_with_the_offset_of_the_given_strain():
    """A disk given above the box re-enters shifted by the Lees–Edwards offset of the given
    strain (x - shift), to 1e-12 a."""
    box = (20.0, 20.0)
    strain = 0.3
    shift = (strain * box[1]) % box[0]
    sim = Simulator.from_arrays(SimConfig(n_particles=2, phi=0.1), [[8.0, 25.0], [2.0, 2.0]],
                                [1.0, 1.0], box, strain=strain)
    np.testing.assert_allclose(sim.pos[0], [(8.0 - shift) % box[0], 5.0], atol=1e-12)
