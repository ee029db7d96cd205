"""``cost.json``, one format for every study (:func:`fcn_gnn.runner.write_cost`): the totals of
a paper study's and a beyond study's job costs, the per-file ledger of the simulation CPU of
the study's run files (a sitting with part of the cache does not shrink ``data_cpu_s``; a file
sampled again replaces its entry; a file written before the ledger keeps its old total), and
the readers of ``docs/studies.md`` / ``docs/beyond.md`` on the new and the old formats."""

import json

import pytest

from fcn_env import SimConfig
from fcn_gnn.beyond_report import cost_lines, size_cost_table
from fcn_gnn.io import write_run
from fcn_gnn.report import study_cost_markdown
from fcn_gnn.runner import cost_totals, write_cost

CFG = SimConfig(n_particles=16, phi=0.6, stress=10.0)

#: a paper study job's cost and a beyond job's cost, as their rows files record them
STUDY_JOB = {"graphs": {"cpu_s": 1.0, "wall_s": 1.5}, "training": {"cpu_s": 10.0, "wall_s": 12.0},
             "evaluation": {"cpu_s": 2.0, "wall_s": 2.5}, "threads": 1}
BEYOND_JOB = {"graphs_cpu_s": 3.0, "training_cpu_s": 20.0, "training_wall_s": 21.0,
              "evaluation_cpu_s": 4.0, "features_mlp_fit_cpu_s": 1.0, "wall_s": 30.0}
SIZE_JOB = {"wall_s": 5.0, "per_size": {"40": {"runs": 2, "sim_cpu_s": 1.0,
                                               "sim_cpu_s_per_frame": 0.5,
                                               "sim_cpu_s_per_strain": 5.0,
                                               "predict_wall_s_per_config": 0.01}}}


def _run_file(cache, key, seed, cpu):
    """A run file ``cache/<key>/seed<seed>.h5`` recording ``cpu`` simulation CPU seconds."""
    path = cache / key / f"seed{seed}.h5"
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_run(path, CFG, [], {}, {"cpu_time": cpu})


@pytest.fixture
def runs(tmp_path):
    cache = tmp_path / "cache"
    return cache, [_run_file(cache, "k1", 0, 10.0), _run_file(cache, "k1", 1, 20.0),
                   _run_file(cache, "k2", 0, 30.0)]


def _sitting(**kw):
    return {"finished_utc": "2026-01-01T00:00:00Z", "wall_s": 1.0, **kw}


def test_totals_of_both_job_shapes_are_flat_sums():
    tot = cost_totals([STUDY_JOB, STUDY_JOB, BEYOND_JOB, SIZE_JOB],
                      [_sitting(sampling={"cpu_s": 7.0, "wall_s": 8.0, "runs": 2}), _sitting()])
    assert tot == {"training_cpu_s": 40.0, "training_wall_s": 45.0, "evaluation_cpu_s": 8.0,
                   "evaluation_wall_s": 5.0, "graphs_cpu_s": 5.0, "graphs_wall_s": 3.0,
                   "features_mlp_fit_cpu_s": 1.0, "wall_s": 35.0, "sampling_cpu_s": 7.0,
                   "sampling_wall_s": 8.0}
    assert "threads" not in tot and not any(k.startswith("per_size") for k in tot)


def test_paper_study_cost_keeps_its_phase_keys(tmp_path, runs):
    _, paths = runs
    out = tmp_path / "results" / "demo"
    cost = write_cost(out, "demo", {"a__paper": STUDY_JOB}, _sitting(
        sampling={"cpu_s": 3.0, "wall_s": 4.0, "runs": 3}), paths, "note")
    assert json.loads((out / "cost.json").read_text()) == cost
    assert cost["training"] == {"cpu_s": 10.0, "wall_s": 12.0}
    assert cost["sampling"] == {"cpu_s": 3.0, "wall_s": 4.0}
    assert cost["graphs"] == {"cpu_s": 1.0, "wall_s": 1.5}
    assert cost["jobs"] == {"a__paper": STUDY_JOB} and cost["jobs_finished"] == 1
    assert cost["data_cpu_s"] == 60.0 and cost["data_files"] == 3 and "scale" not in cost
    assert cost["run_files"] == {"k1/seed0.h5": 10.0, "k1/seed1.h5": 20.0, "k2/seed0.h5": 30.0}
    assert "before_ledger" not in cost


def test_partial_cache_does_not_shrink_data_cpu(tmp_path, runs):
    _, paths = runs
    out = tmp_path / "noise"
    write_cost(out, "noise", {"j": BEYOND_JOB}, _sitting(), paths, "n", scale="smoke")
    paths[1].unlink()  # a sitting whose cache holds only part of the study's files
    cost = write_cost(out, "noise", {"j": BEYOND_JOB}, _sitting(), paths, "n", scale="smoke")
    assert cost["data_cpu_s"] == 60.0 and cost["data_files"] == 3
    assert cost["run_files"]["k1/seed1.h5"] == 20.0
    assert len(cost["sittings"]) == 2 and cost["scale"] == "smoke"
    # a file the study no longer reads leaves the ledger
    cost = write_cost(out, "noise", {}, _sitting(), paths[:1], "n", scale="smoke")
    assert cost["run_files"] == {"k1/seed0.h5": 10.0} and cost["data_cpu_s"] == 10.0


def test_a_file_sampled_again_replaces_its_entry(tmp_path, runs):
    cache, paths = runs
    out = tmp_path / "demo"
    write_cost(out, "demo", {}, _sitting(), paths, "n")
    _run_file(cache, "k2", 0, 35.5)
    cost = write_cost(out, "demo", {}, _sitting(), paths, "n")
    assert cost["run_files"]["k2/seed0.h5"] == 35.5
    assert cost["data_cpu_s"] == 65.5 and cost["data_files"] == 3


def test_old_total_is_kept_before_the_ledger(tmp_path, runs):
    """A cost.json written before the ledger: the part of its total that the cache does not
    hold now stays as ``before_ledger``; files entering the ledger later take theirs out of it
    (never below zero), so the total never shrinks and no file counts twice."""
    cache, paths = runs
    out = tmp_path / "phi_sigma"
    out.mkdir()
    old = {"study": "phi_sigma", "training": {"cpu_s": 5.0, "wall_s": 6.0},
           "sampling": {"cpu_s": 1.0, "wall_s": 1.0}, "data_cpu_s": 100.0, "data_files": 5,
           "jobs_finished": 1, "sittings": [_sitting(sampling={"cpu_s": 1.0, "wall_s": 1.0})]}
    (out / "cost.json").write_text(json.dumps(old))
    paths[2].unlink()
    cost = write_cost(out, "phi_sigma", {}, _sitting(), paths, "n")
    assert cost["before_ledger"] == {"cpu_s": 70.0, "files": 3}
    assert cost["data_cpu_s"] == 100.0 and cost["data_files"] == 5
    assert cost["sampling"] == {"cpu_s": 1.0, "wall_s": 1.0}  # summed over the sittings
    _run_file(cache, "k2", 0, 30.0)  # back in the cache: one of the files counted before
    cost = write_cost(out, "phi_sigma", {}, _sitting(), paths, "n")
    assert cost["before_ledger"] == {"cpu_s": 40.0, "files": 2}
    assert cost["data_cpu_s"] == 100.0 and cost["data_files"] == 5
    more = [*paths, _run_file(cache, "k3", 0, 45.0), _run_file(cache, "k3", 1, 1.0),
            _run_file(cache, "k3", 2, 1.0)]
    cost = write_cost(out, "phi_sigma", {}, _sitting(), more, "n")
    assert "before_ledger" not in cost  # used up: the ledger holds more than the old total
    assert cost["data_cpu_s"] == 107.0 and cost["data_files"] == 6


def _old_study_cost():
    """A paper study's cost.json as written before the one writer (results/mu_r, shortened)."""
    return {"study": "mu_r", "graphs": {"cpu_s": 1.0, "wall_s": 2.0},
            "training": {"cpu_s": 300.0, "wall_s": 310.0},
            "evaluation": {"cpu_s": 40.0, "wall_s": 41.0},
            "sampling": {"cpu_s": 800.0, "wall_s": 500.0}, "data_cpu_s": 842.2,
            "data_files": 60, "jobs_finished": 4,
            "sittings": [_sitting(untrainable=[{"train": "t1", "inputs": "paper",
                                                "jammed_starts": 4, "starts": 4,
                                                "frames": 0}])], "note": "old"}


def _old_beyond_cost():
    """A beyond study's cost.json as written before the one writer (results/size, shortened)."""
    return {"study": "size", "scale": "full", "totals": {"wall_s": 5.0}, "data_cpu_s": 1475.4,
            "data_files": 28, "jobs": {"train_phi0.7_stress10__paper": SIZE_JOB},
            "sittings": [_sitting()], "note": "old"}


def test_study_reader_takes_the_old_and_the_new_format(tmp_path, runs):
    _, paths = runs
    new = write_cost(tmp_path / "demo", "demo", {"a__paper": STUDY_JOB},
                     _sitting(sampling={"cpu_s": 3.0, "wall_s": 4.0, "runs": 3},
                              untrainable=[{"train": "t1", "inputs": "paper",
                                            "jammed_starts": 4, "starts": 4, "frames": 0}]),
                     paths, "n")
    for c, want in ((new, ["| sampling | 3 | 4 |", "| training | 10 | 12 |", "| 60 | – |"]),
                    (_old_study_cost(), ["| sampling | 800 | 500 |", "| training | 300 | 310 |",
                                         "| 842 | – |"])):
        text = "\n".join(study_cost_markdown(c))
        for w in want:
            assert w in text, (w, text)
        assert "Training condition `t1`: all 4 starts shear-jammed" in text


def test_beyond_readers_take_the_old_and_the_new_format(tmp_path, runs):
    _, paths = runs
    old_dir, new_dir = tmp_path / "old" / "size", tmp_path / "new" / "size"
    old_dir.mkdir(parents=True)
    (old_dir / "cost.json").write_text(json.dumps(_old_beyond_cost()))
    write_cost(new_dir, "size", {"train_phi0.7_stress10__paper": SIZE_JOB}, _sitting(), paths,
               "n", scale="full")
    for d, data in ((old_dir, "1475 CPU-s (28 runs)"), (new_dir, "60 CPU-s (3 runs)")):
        text = "\n".join(cost_lines(d))
        assert "wall s 5" in text and data in text, text
        table = "\n".join(size_cost_table(d))
        assert "| 40 | 5.0 | 0.25 | 0.5 | 0.010 |" in table, table
