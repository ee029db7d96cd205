"""Property-based tests (hypothesis) at the entrances that take users' positions.

For random bidisperse configurations (radii 1 and 1.4, any number of each, 2-40 disks, area
fraction 0.2-0.85, aspect 0.5-2, a box at least twice the graph cut-off), every particle put in
its own periodic image (up to three boxes away, through the Lees-Edwards lattice), the whole
configuration translated (by +-L/2, +-L or a random amount), any Lees-Edwards shift (-3 Lx to
3 Lx) and any cut-off ``max_gap`` in (0.01, 1.5):

* ``pairs_within`` finds the pairs, separations and distances of the brute-force search of the
  configuration in the box (``pairs_reference``, which tries every periodic image);
* ``build_graph`` is the graph of the wrapped configuration, bit for bit, with the brute-force
  edges; ``build_features``' overlaps likewise;
* the predictor builds that graph too, and its probabilities are those of the wrapped
  configuration.

Pairs whose reduced gap is within 1e-9 of ``max_gap`` may fall either side of the cut-off by
round-off (the images differ from the box positions in the last bits); they are left out of the
comparison with brute force, and counted (``hypothesis.event``).

Profiles: ``graph-ci`` (default: 30 examples per test, a few seconds in all) and
``graph-thorough`` (``HYPOTHESIS_PROFILE=thorough``: 400 examples per test).  No example
database is written (``database=None``).
"""

import os

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from fcn_env.geometry import wrap_positions
from fcn_env.graph import build_graph, pairs_reference
from fcn_env.neighbors import pairs_within
from fcn_gnn.graphs import build_features

settings.register_profile("graph-ci", max_examples=30, deadline=None, database=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("graph-thorough", max_examples=400, deadline=None, database=None,
                          suppress_health_check=[HealthCheck.too_slow])
#: the profile of this file (not loaded globally, so other files' settings are untouched)
PROFILE = settings(settings.get_profile(
    "graph-thorough" if os.environ.get("HYPOTHESIS_PROFILE") == "thorough" else "graph-ci"))

def wrapped_positions(pos, box, shift):
    """A wrapped copy (the simulator's in-place Lees-Edwards wrap)."""
    out = np.array(pos, dtype=np.float64, copy=True)
    wrap_positions(out, float(box[0]), float(box[1]), float(shift))
    return out


#: reduced gaps this close to the cut-off may be on either side of it by round-off
BORDER = 1e-9


@st.composite
def configurations(draw, max_gap=None):
    """``(positions in the box, moved positions, radii, box, shift, max_gap)``; ``max_gap``
    is drawn unless given."""
    n = draw(st.integers(2, 40))
    large = np.asarray(draw(hnp.arrays(np.bool_, n)))
    radii = np.where(large, 1.4, 1.0)
    phi = draw(st.floats(0.2, 0.85))
    aspect = draw(st.floats(0.5, 2.0))
    max_gap = draw(st.floats(0.01, 1.5)) if max_gap is None else max_gap
    lx = float(np.sqrt(np.pi * np.sum(radii**2) / (phi * aspect)))
    ly = aspect * lx
    # twice the graph cut-off (of the widened brute-force search too)
    need = 2.0 * 2.0 * radii.max() * (1.0 + 0.5 * (max_gap + 1e-6))
    lx, ly = max(lx, need), max(ly, need)
    frac = draw(hnp.arrays(np.float64, (n, 2), elements=st.floats(0.0, 1.0, exclude_max=True)))
    pos = np.asarray(frac) * [lx, ly]
    shift = draw(st.floats(-3.0, 3.0)) * lx
    k = np.asarray(draw(hnp.arrays(np.int64, (n, 2), elements=st.integers(-3, 3))))
    offset = draw(st.sampled_from([(0.0, 0.0), (0.5, 0.0), (-0.5, 0.0), (0.0, 0.5),
                                   (0.0, -0.5), (1.0, 0.0), (0.0, -1.0), None]))
    if offset is None:
        offset = (draw(st.floats(-1.0, 1.0)), draw(st.floats(-1.0, 1.0)))
    moved = pos + np.stack([k[:, 0] * lx + k[:, 1] * shift, k[:, 1] * ly], axis=1) \
        + np.asarray(offset) * [lx, ly]
    # the translation moves the configuration as a whole: the truth is the translated one
    # in the box, whose pairs and separations are those of ``pos``
    return pos, moved, radii, (lx, ly), shift, max_gap


def _assert_brute_force(got_pairs, pos, radii, box, shift, max_gap, got_sep=None):
    """``got_pairs`` are the brute-force pairs of ``pos`` (but pairs on the cut-off, which
    may fall either way), with the brute-force ``(dx, dy, r)`` where ``got_sep`` is given."""
    ref = pairs_reference(pos, radii, box, shift, max_gap)
    wide = pairs_reference(pos, radii, box, shift, max_gap + 10 * BORDER)
    s = radii[wide[0][:, 0]] + radii[wide[0][:, 1]]
    xi = dict(zip(map(tuple, wide[0].tolist()), 2.0 * (wide[3] - s) / s, strict=True))
    keys_g = {tuple(p): k for k, p in enumerate(np.asarray(got_pairs).tolist())}
    keys_r = {tuple(p): k for k, p in enumerate(ref[0].tolist())}
    for p in set(keys_g) ^ set(keys_r):
        assert p in xi and abs(xi[p] - max_gap) < BORDER, \
            f"pair {p}: xi={xi.get(p)!r}, max_gap={max_gap!r}"
        event("a pair on the cut-off")
    if got_sep is None:
        return
    common = sorted(set(keys_g) & set(keys_r))
    ig, ir = [keys_g[p] for p in common], [keys_r[p] for p in common]
    atol = 1e-9 * (1.0 + np.abs(np.asarray(box)).max() + abs(shift))
    for a, b in zip(got_sep, ref[1:], strict=True):
        np.testing.assert_allclose(np.asarray(a)[ig], np.asarray(b)[ir], rtol=0, atol=atol)


@PROFILE
@given(configurations())
def test_pairs_within_any_image_and_shift_is_brute_force(conf):
    pos, moved, radii, box, shift, max_gap = conf
    got = pairs_within(moved, radii, box, shift, max_gap)
    _assert_brute_force(got[0], pos, radii, box, shift, max_gap, got_sep=got[1:])
    assert np.all(got[0][:, 0] < got[0][:, 1])
    # and exactly the pairs of the wrapped configuration
    wrapped = wrapped_positions(moved, box, shift)
    for a, b in zip(got, pairs_within(wrapped, radii, box, shift, max_gap), strict=True):
        np.testing.assert_array_equal(a, b)


@PROFILE
@given(configurations(), st.sampled_from(["paper", "paper+gap", "paper+xi"]))
def test_build_graph_any_image_is_the_wrapped_graph_and_brute_force(conf, edge_features):
    pos, moved, radii, box, shift, max_gap = conf
    wrapped = wrapped_positions(moved, box, shift)
    assert np.all((wrapped >= 0) & (wrapped < np.asarray(box)))
    kw = dict(max_gap=max_gap, node_features="radius+coordination",
              edge_features=edge_features)
    g = build_graph(moved, radii, box, shift, **kw)
    for a, b in zip(g, build_graph(wrapped, radii, box, shift, **kw), strict=True):
        np.testing.assert_array_equal(a, b)
    (gm, om), (gw, ow) = (build_features(p, radii, box, shift, max_gap=max_gap,
                                         extra_edge_features=("overlap",))
                          for p in (moved, wrapped))
    np.testing.assert_array_equal(gm.edges, gw.edges)
    np.testing.assert_array_equal(om, ow)
    # the first half of the links are the brute-force pairs, the second half their reverses
    m = len(g.edge_links) // 2
    _assert_brute_force(g.edge_links[:m], pos, radii, box, shift, max_gap)
    np.testing.assert_array_equal(g.edge_links[m:], g.edge_links[:m, ::-1])


@pytest.fixture(scope="module")
def predictor():
    from fcn_gnn import FCNPredictor
    from fcn_gnn.model import DeepGCN

    torch.manual_seed(0)
    torch.set_num_threads(1)
    model = DeepGCN(1, 5, hidden=8)
    return FCNPredictor(model, {"node_features": "radius", "edge_features": "paper"})


@PROFILE
@given(conf=configurations(max_gap=0.5))
def test_predictor_graph_any_image_is_the_wrapped_graph(predictor, conf):
    pos, moved, radii, box, shift, max_gap = conf
    wrapped = wrapped_positions(moved, box, shift)
    x, ei, ea = predictor.inputs(moved, radii, box, shift)
    xw, eiw, eaw = predictor.inputs(wrapped, radii, box, shift)
    assert torch.equal(x, xw) and torch.equal(ei, eiw) and torch.equal(ea, eaw)
    np.testing.assert_array_equal(predictor.predict_proba(moved, radii, box, shift),
                                  predictor.predict_proba(wrapped, radii, box, shift))
    # its edges are the brute-force pairs of its own cut-off
    _assert_brute_force(ei[:, : ei.shape[1] // 2].T.numpy(), pos, radii, box, shift, 0.5)
