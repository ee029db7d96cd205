"""The two installs (pyproject.toml): ``pip install .`` gives the simulator and the environment,
which import and run without the learning stack; the extra ``gnn`` adds it, and importing
``fcn_gnn`` without it says which extra to install.

The learning stack is made unimportable in a subprocess by a ``sys.meta_path`` finder that raises
``ImportError`` for torch, torch_geometric, hydra, omegaconf, tensorboard and joblib (the names
the ``gnn`` extra brings), so the checks hold on a machine that has them installed.
"""

import importlib.metadata
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LEARNING = ("torch", "torch_geometric", "hydra", "omegaconf", "tensorboard", "joblib")

#: prepended to each subprocess: no module of LEARNING (or below it) can be imported
BLOCK = f"""
import sys
from importlib.abc import MetaPathFinder

BLOCKED = {LEARNING!r}


class Block(MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"No module named {{name!r}} (blocked by the test)", name=name)
        return None


for mod in [m for m in sys.modules if m.split(".")[0] in BLOCKED]:
    del sys.modules[mod]
sys.meta_path.insert(0, Block())
"""

ENV_RUN = """
import numpy as np
import gymnasium as gym

import fcn_env
import fcn_env.env
from fcn_env import SimConfig, Simulator

sim = Simulator(SimConfig(n_particles=24, phi=0.65, stress=10.0, seed=0))
summary = sim.advance(strain=0.004)
assert summary["steps"] > 0, summary
env = gym.make("fcn_env/ShearSuspension-v0", n_particles=24, phi=0.65, strain_per_step=0.002)
obs, info = env.reset(seed=0)
for _ in range(3):
    obs, reward, term, trunc, info = env.step(np.array([1.0], np.float32))
obs, info = env.reset(seed=1)
env.close()
loaded = sorted({m.split(".")[0] for m in sys.modules} & set(BLOCKED))
assert not loaded, loaded
print("OK")
"""


def _run(code):
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-c", BLOCK + code], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)


def test_simulator_and_env_run_without_the_learning_stack():
    r = _run(ENV_RUN)
    assert r.returncode == 0 and r.stdout.strip().endswith("OK"), r.stderr[-3000:]


def test_fcn_gnn_without_the_gnn_extra_names_the_extra():
    r = _run("import fcn_gnn.predict\n")
    assert r.returncode != 0
    assert "pip install 'fcn[gnn]'" in r.stderr, r.stderr[-3000:]


def test_base_install_leaves_the_learning_stack_to_the_gnn_extra():
    """The installed distribution's base requirements name none of LEARNING's distributions;
    the extra ``gnn`` names them all (read from the installed metadata, which pip built from
    pyproject.toml, so this runs on every supported Python), and the README's and CI's
    install commands include it."""
    reqs = importlib.metadata.requires("fcn") or []

    def name(req):
        return req.split(";")[0].split("[")[0].split("=")[0].split(">")[0].split("<")[0].strip()

    base = {name(r) for r in reqs if ";" not in r}
    gnn = {name(r) for r in reqs if 'extra == "gnn"' in r}
    learning = {"torch", "torch-geometric", "hydra-core", "tensorboard", "joblib"}
    assert base and not base & learning, base
    assert learning <= gnn, gnn
    assert '".[gnn,cpu,dev]"' in (ROOT / "README.md").read_text()
    assert '".[gnn,cpu,dev]"' in (ROOT / ".ci" / "run").read_text()


def test_wheel_ships_the_hydra_configs_and_templates(tmp_path):
    """A non-editable install (a wheel: what ``pip install "fcn[gnn] @ git+..."`` builds on a
    cluster) carries every Hydra config of ``fcn_gnn/conf`` (``fcn_gnn.CONF_DIR``, which
    ``python -m fcn_gnn.train`` / ``sample`` and the studies compose from) and every document
    template, so those commands work outside a checkout."""
    import zipfile

    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(tmp_path), str(ROOT)], check=True, capture_output=True)
    wheel, = tmp_path.glob("fcn-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    want = {p.relative_to(ROOT).as_posix() for d in ("fcn_gnn/conf", "fcn_gnn/templates")
            for p in (ROOT / d).rglob("*") if p.is_file() and p.suffix in (".yaml", ".md")}
    assert len(want) >= 30
    assert want <= names, sorted(want - names)
