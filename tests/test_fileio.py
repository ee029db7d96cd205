"""fcn_env.fileio: the project's atomic write and the checkpoint checksum."""

import os

import numpy as np
import pytest

from fcn_env.fileio import array_checksum, atomic_write, atomic_write_text


def test_atomic_write_replaces_on_success_and_keeps_the_old_file_on_failure(tmp_path):
    p = tmp_path / "sub" / "f.txt"
    atomic_write_text(p, "one")
    assert p.read_text() == "one"
    with pytest.raises(RuntimeError), atomic_write(p) as tmp:
        tmp.write_text("half")
        raise RuntimeError("interrupted")
    assert p.read_text() == "one"
    assert os.listdir(p.parent) == ["f.txt"]  # no temporary left behind
    with atomic_write(p, suffix=".tmp.npz") as tmp:
        assert tmp.name.endswith(".tmp.npz") and tmp.parent == p.parent
        np.savez(tmp, a=np.arange(3))
    assert np.load(p)["a"].tolist() == [0, 1, 2]


def test_array_checksum_sees_values_dtypes_and_names_not_order():
    a = {"x": np.arange(4.0), "n": 3}
    ref = array_checksum(a.items())
    assert array_checksum(reversed(list(a.items()))) == ref
    assert array_checksum({"x": np.arange(4.0) + 1e-12, "n": 3}.items()) != ref
    assert array_checksum({"x": np.arange(4), "n": 3}.items()) != ref  # int dtype
    assert array_checksum({"y": np.arange(4.0), "n": 3}.items()) != ref
