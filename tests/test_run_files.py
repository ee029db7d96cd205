"""Run files carry a whole-file check (issue 21, item 4): the SHA-256 of every dataset and of
the header, verified on read, so a dataset rewritten by hand (HDF5 recomputes its Fletcher-32)
or an edited config is refused, and a cache checked by header only does not pass damaged
frames into a study.  Files written before the record existed read with a warning."""

import json
import logging
from pathlib import Path

import h5py
import numpy as np
import pytest

from fcn_env import SimConfig
from fcn_gnn.io import DatasetError, Frame, read_header, read_run, write_run

CFG = SimConfig(n_particles=16, phi=0.6, stress=10.0)
STEADY = dict(warmup_strain=0.02, frame_interval=0.01, rheology_interval=0.01)


def _frames(n_frames=3, n=16, seed=0):
    """Synthetic frames (random values of the right shapes): the format, not the physics."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n_frames):
        m = 5
        pairs = np.sort(rng.choice(n, size=(m, 2), replace=False), axis=1)
        out.append(Frame(positions=rng.random((n, 2)) * 8, radii=rng.choice([1.0, 1.4], n),
                         angles=rng.random(n), box=np.array([8.0, 8.0]), shift=0.1 * k,
                         strain=0.01 * k, shear_rate=0.3, stress=rng.random((2, 2)),
                         contact_pairs=pairs, contact_states=rng.integers(1, 4, m).astype(np.int8),
                         normal_forces=rng.random(m), tangential_forces=rng.random((m, 2)),
                         node_labels=rng.integers(0, 2, n).astype(np.int8), time=0.1 * k,
                         eta_r=12.0, packing_seed=7))
    return out


def _write(path):
    return write_run(path, CFG, _frames(), {"strain": np.linspace(0, 0.03, 4),
                                            "eta_r": np.arange(4.0)}, {"mode": "steady"})


def _rewrite(path, name, fn):
    """Replace dataset ``name`` by ``fn(values)`` with the writer's filters (so its Fletcher-32
    checksums are valid), as a script editing the file would."""
    with h5py.File(path, "r+") as f:
        old = f[name][()]
        del f[name]
        f.create_dataset(name, data=fn(old), compression="gzip", shuffle=True,
                         fletcher32=True, chunks=True)
    with h5py.File(path, "r") as f:
        assert f[name].fletcher32 and f[name][()].shape == old.shape  # reads without error


def test_a_dataset_rewritten_with_valid_fletcher32_is_refused(tmp_path):
    """node_labels flipped (or a rheology series changed) and stored with fresh per-chunk
    checksums: the read that uses the dataset refuses it, naming the file and the dataset."""
    p = _write(tmp_path / "run.h5")
    assert read_run(p).frames[1].node_labels.dtype == np.int8
    _rewrite(p, "frames/node_labels", lambda v: (1 - v).astype(np.int8))
    with pytest.raises(DatasetError, match=r"run\.h5: dataset frames/node_labels does not "
                                           r"match its SHA-256 recorded in dataset_sha256"):
        read_run(p)
    assert read_run(p, frames=False).frames == []  # the header and the rheology are intact

    q = _write(tmp_path / "rheo.h5")
    _rewrite(q, "rheology/eta_r", lambda v: v * 1.01)
    with pytest.raises(DatasetError, match=r"rheo\.h5: dataset rheology/eta_r does not match"):
        read_run(q, frames=False)


@pytest.mark.parametrize("edit", ["config", "manifest", "added", "removed", "n_frames"])
def test_the_header_check_sees_an_edited_config_manifest_or_dataset_list(tmp_path, edit):
    """The cheap checks (read_header, read_run(frames=False): no frame read) refuse an edited
    config_json, a dataset_sha256 rewritten to match a changed dataset, a dataset added or
    removed, and an edited frame count."""
    p = _write(tmp_path / "run.h5")
    with h5py.File(p, "r+") as f:
        if edit == "config":
            cfg = json.loads(f.attrs["config_json"])
            cfg["phi"] = 0.7
            f.attrs["config_json"] = json.dumps(cfg, sort_keys=True)
        elif edit == "manifest":
            from fcn_common.fileio import array_checksum

            labels = (1 - f["frames/node_labels"][()]).astype(np.int8)
            del f["frames/node_labels"]
            f.create_dataset("frames/node_labels", data=labels)
            man = json.loads(f.attrs["dataset_sha256"])
            man["frames/node_labels"] = array_checksum([("frames/node_labels", labels)])
            f.attrs["dataset_sha256"] = json.dumps(man, sort_keys=True)
        elif edit == "added":
            f["rheology"].create_dataset("Z", data=np.zeros(4))
        elif edit == "removed":
            del f["rheology/eta_r"]
        else:
            f.attrs["n_frames"] = 2
    want = (r"datasets \['rheology/(Z|eta_r)'\] are not those recorded" if edit in (
        "added", "removed") else r"do not match header_sha256")
    for read in (read_header, lambda q: read_run(q, frames=False), read_run):
        with pytest.raises(DatasetError, match=rf"run\.h5: .*{want}"):
            read(p)


def test_a_cache_checked_by_header_does_not_pass_damaged_frames_into_a_study(tmp_path):
    """The studies take their runs from ensure_dataset(verify="header") (fcn_gnn.study._paths)
    and read the frames with FCNDataset.from_runs: a damaged node_labels passes the header
    check but stops the frames' read; verify="full" refuses it at once, and
    on_corrupt="regenerate" samples it again under the same cache key."""
    from fcn_gnn.dataset import FCNDataset
    from fcn_gnn.sample import ensure_dataset

    kw = dict(progress=False, **STEADY)
    (path,) = ensure_dataset(CFG, "steady", 2, [0], tmp_path, **kw)
    good = read_run(path).frames
    _rewrite(path, "frames/node_labels", lambda v: (1 - v).astype(np.int8))
    assert ensure_dataset(CFG, "steady", 2, [0], tmp_path, verify="header", **kw) == [path]
    with pytest.raises(DatasetError, match=r"seed_0\.h5: dataset frames/node_labels"):
        FCNDataset.from_runs([path], name="train")
    with pytest.raises(DatasetError, match=r"seed_0\.h5: dataset frames/node_labels"):
        ensure_dataset(CFG, "steady", 2, [0], tmp_path, verify="full", **kw)
    again = ensure_dataset(CFG, "steady", 2, [0], tmp_path, on_corrupt="regenerate", **kw)
    assert again == [path] and path.with_name(path.name + ".corrupt").is_file()
    for a, b in zip(read_run(path).frames, good, strict=True):
        np.testing.assert_array_equal(a.node_labels, b.node_labels)
    assert len(FCNDataset.from_runs([path], name="train")) == 2


def test_a_run_file_without_content_hashes_reads_with_one_warning(tmp_path, caplog):
    """A file written before the record existed (no dataset_sha256 / header_sha256: caches
    made before 2026-12-18) keeps working, checked per chunk only, and says so once."""
    p = _write(tmp_path / "old.h5")
    ref = read_run(p)
    with h5py.File(p, "r+") as f:
        for k in ("dataset_sha256", "header_sha256"):
            if k in f.attrs:
                del f.attrs[k]
    with caplog.at_level(logging.WARNING, logger="fcn_gnn.io"):
        runs = [read_run(p), read_run(p, frames=False)]
        read_header(p)
    warned = [r.getMessage() for r in caplog.records if "content hashes" in r.getMessage()]
    assert len(warned) == 1 and "old.h5" in warned[0] and "regenerate" in warned[0]
    assert runs[0].config == ref.config and len(runs[0].frames) == 3
    for a, b in zip(runs[0].frames, ref.frames, strict=True):
        np.testing.assert_array_equal(a.node_labels, b.node_labels)


def test_studies_status_counts_the_runs_in_the_cache_and_estimates_what_is_left(tmp_path,
                                                                                capsys):
    """``python -m fcn_gnn.studies status``: a condition with one of two runs sampled shows
    1/2, the CPU its run file records and, for the missing run, that CPU again as the estimate;
    an untouched condition 0/2 with no estimate, or with the CPU per run of its cache key's other
    seeds where it has some; starts that ended in a confirmed arrest are counted."""
    from fcn_gnn.conditions import Condition
    from fcn_gnn.runner import run_file_cpu
    from fcn_gnn.studies import condition_status, sample_conditions, status_table

    def cond(name, seeds):
        return Condition("smoke", "train", name, dict(n_particles=24, phi=0.70, stress=10.0,
                                                      mu_s=0.5),
                         dict(mode="steady", n_frames=1, warmup_strain=0.01,
                              frame_interval=0.01), seeds)

    ((_, _, path, _),) = sample_conditions([cond("a", (0,))], tmp_path, 1, log=lambda m: None)
    cpu = run_file_cpu(Path(path))
    assert cpu is not None and cpu > 0.0
    half, none = cond("a", (0, 1)), Condition("smoke", "test", "b", dict(
        n_particles=24, phi=0.72, stress=10.0, mu_s=0.5), dict(
        mode="steady", n_frames=1, warmup_strain=0.01, frame_interval=0.01), (1000, 1001))
    rows = condition_status([half, none], tmp_path)
    assert [(r["runs"], r["of"]) for r in rows] == [(1, 2), (0, 2)]
    assert rows[0]["cpu_s"] == pytest.approx(cpu) and rows[0]["cpu_s_left"] == pytest.approx(cpu)
    assert rows[1]["cpu_s"] == 0.0 and rows[1]["cpu_s_left"] is None
    text = status_table(rows)
    assert "smoke: 0 of 2 conditions complete" in text and "1 conditions without an" in text
    # no run of its own yet, but its sampling (cache key) has one from another seed: estimated
    other = condition_status([cond("a", (7, 8))], tmp_path)[0]
    assert (other["runs"], other["cpu_s_left"]) == (0, pytest.approx(2 * cpu))
    assert rows[0]["arrested"] == 0 and "arrested" in text.splitlines()[0]
    # the start of the sampled run, rewritten as a confirmed arrest, is counted arrested
    from fcn_gnn.io import read_run, write_run

    run = read_run(path)
    meta = dict(run.attrs["meta"])
    meta["arrest_starts"] = [dict(meta["arrest_starts"][0], state="arrested",
                                  strain_at_arrest=0.01)]
    write_run(path, run.config, run.frames, run.rheology, meta, complete=True)
    assert condition_status([half], tmp_path)[0]["arrested"] == 1


def test_studies_cli_lists_the_conditions_of_a_study_beyond_the_paper(tmp_path, capsys):
    """``python -m fcn_gnn.studies list|status|sample`` takes a study beyond the paper: the
    conditions it reads (sliding reads the noise study's), filtered by --role and --only."""
    from fcn_gnn.beyond_specs import sampled_conditions
    from fcn_gnn.studies import main

    main(["list", "sliding", "--role", "train", "--cache-dir", str(tmp_path)])
    listed = [ln.split()[1] for ln in capsys.readouterr().out.splitlines()]
    assert listed == [c.name for c in sampled_conditions("noise") if c.role == "train"]
    assert listed  # the noise study trains on something
    main(["status", "noise", "--only", "^test_phi0.7_", "--cache-dir", str(tmp_path)])
    out = capsys.readouterr().out
    assert "test_phi0.7_stress10" in out and "0/4" in out and "train_" not in out
    with pytest.raises(SystemExit):
        main(["list", "nonsense"])
