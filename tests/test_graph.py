"""fcn_env.graph: the graph builder against a brute-force search, features, labels, PyG."""

import numpy as np
import pytest

from fcn_env.graph import (
    EDGE_FEATURES,
    GraphObs,
    build_graph,
    edge_contact_states,
    edge_labels,
    pairs_reference,
)
from fcn_gnn.graphs import to_pyg


def _random_config(n=40, phi=0.6, seed=0, shift_frac=0.37):
    rng = np.random.default_rng(seed)
    radii = np.where(np.arange(n) % 3 == 0, 1.4, 1.0)
    area = np.pi * np.sum(radii**2) / phi
    lx = np.sqrt(area / 1.3)
    ly = area / lx
    pos = rng.random((n, 2)) * [lx, ly]
    return pos, radii, (lx, ly), shift_frac * lx


def _crossing_config(shift):
    """Two disks touching across the top/bottom boundary through the sheared image."""
    lx, ly = 12.0, 10.0
    radii = np.array([1.0, 1.0, 1.4])
    # particle 1 near the top at x = 3; its image below the box sits at x = 3 - shift
    pos = np.array([[(3.0 - shift) % lx + 0.3, 0.5], [3.0, ly - 1.2], [7.0, 5.0]])
    return pos, radii, (lx, ly)


def _as_set(pairs):
    return {tuple(p) for p in np.asarray(pairs).tolist()}


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("shift_frac", [0.0, 0.37, 0.91])
def test_pairs_match_brute_force(seed, shift_frac):
    pos, radii, box, shift = _random_config(seed=seed, shift_frac=shift_frac)
    g = build_graph(pos, radii, box, shift, max_gap=0.5)
    ref_pairs, rdx, rdy, rr = pairs_reference(pos, radii, box, shift, 0.5)
    m = len(ref_pairs)
    assert m > 10
    assert g.edge_links.shape == (2 * m, 2)
    assert _as_set(g.edge_links[:m]) == _as_set(ref_pairs)
    # first half i<j, second half the reverses in the same order
    assert np.all(g.edge_links[:m, 0] < g.edge_links[:m, 1])
    np.testing.assert_array_equal(g.edge_links[m:], g.edge_links[:m, ::-1])
    # features of link (i -> j): r_j - r_i = -(r_i - r_j) of the reference
    lookup = {p: k for k, p in enumerate(map(tuple, ref_pairs.tolist()))}
    k = np.array([lookup[tuple(p)] for p in g.edge_links[:m].tolist()])
    np.testing.assert_allclose(g.edges[:m, 0], rr[k], rtol=1e-6)
    np.testing.assert_allclose(g.edges[:m, 1], -rdx[k], atol=1e-5)
    np.testing.assert_allclose(g.edges[:m, 2], -rdy[k], atol=1e-5)
    np.testing.assert_allclose(g.edges[m:, 1], rdx[k], atol=1e-5)
    np.testing.assert_allclose(g.edges[:m, 3], -rdy[k] / rr[k], atol=1e-6)
    np.testing.assert_allclose(g.edges[:m, 4], -rdx[k] / rr[k], atol=1e-6)


def test_pair_across_lees_edwards_boundary():
    shift = 4.7
    pos, radii, box = _crossing_config(shift)
    g = build_graph(pos, radii, box, shift, max_gap=0.5)
    ref = pairs_reference(pos, radii, box, shift, 0.5)[0]
    assert (0, 1) in _as_set(ref)
    assert _as_set(g.edge_links[: len(g.edge_links) // 2]) == _as_set(ref)
    # link 0 -> 1 points up through the boundary: from (x0, 0.5) to the image of 1 at
    # (3 - shift, -1.2): dy = -1.7, dx = -0.3
    k = [tuple(p) for p in g.edge_links.tolist()].index((0, 1))
    np.testing.assert_allclose(g.edges[k, 1:3], [-0.3, -1.7], atol=1e-5)
    # without the shift the same positions are far apart: the LE image is what connects them
    g0 = build_graph(pos, radii, box, 0.0, max_gap=0.5)
    assert (0, 1) not in _as_set(g0.edge_links)


def test_node_features_dtypes_and_gap_features():
    pos, radii, box, shift = _random_config(phi=0.75, seed=3)
    g = build_graph(pos, radii, box, shift, edge_features="paper+gap",
                    node_features="radius+coordination")
    assert isinstance(g, GraphObs)
    assert g.nodes.dtype == np.float32 and g.edges.dtype == np.float32
    assert g.edge_links.dtype == np.int64
    assert g.nodes.shape == (len(radii), 2) and g.edges.shape[1] == 6
    np.testing.assert_array_equal(g.nodes[:, 0], radii.astype(np.float32))
    i, j = g.edge_links[:, 0], g.edge_links[:, 1]
    gap = g.edges[:, 0].astype(np.float64) - radii[i] - radii[j]
    np.testing.assert_allclose(g.edges[:, 5], gap, atol=1e-5)
    # coordination = number of overlapping neighbours
    half = len(i) // 2
    touching = g.edges[:half, 5] < 0
    z = np.bincount(i[:half][touching], minlength=len(radii)) + \
        np.bincount(j[:half][touching], minlength=len(radii))
    np.testing.assert_array_equal(g.nodes[:, 1], z)
    assert z.sum() > 0
    gx = build_graph(pos, radii, box, shift, edge_features="paper+xi")
    s = radii[i] + radii[j]
    np.testing.assert_allclose(gx.edges[:, 5], 2 * gap / s, atol=1e-5)
    assert np.all(gx.edges[:, 5] < 0.5)
    assert set(EDGE_FEATURES) == {"paper", "paper+gap", "paper+xi"}


def test_max_gap_cutoff_is_the_reduced_gap():
    pos, radii, box, shift = _random_config(seed=4)
    for max_gap in (0.05, 0.5, 1.5):
        g = build_graph(pos, radii, box, shift, max_gap=max_gap, edge_features="paper+xi")
        ref = pairs_reference(pos, radii, box, shift, max_gap)[0]
        assert len(g.edge_links) == 2 * len(ref)
        if len(ref):
            assert g.edges[:, 5].max() < max_gap


def test_empty_graph():
    radii = np.ones(3)
    pos = np.array([[1.0, 1.0], [10.0, 10.0], [1.0, 10.0]])
    g = build_graph(pos, radii, (20.0, 20.0), 3.0)
    assert g.edges.shape == (0, 5) and g.edge_links.shape == (0, 2)
    assert g.nodes.shape == (3, 1)


def test_bad_options_name_the_parameter():
    pos, radii, box, shift = _random_config()
    with pytest.raises(ValueError, match="edge_features='nope'.*allowed"):
        build_graph(pos, radii, box, shift, edge_features="nope")
    with pytest.raises(ValueError, match="node_features='nope'.*allowed"):
        build_graph(pos, radii, box, shift, node_features="nope")
    with pytest.raises(ValueError, match="max_gap"):
        build_graph(pos, radii, box, shift, max_gap=-1.0)
    with pytest.raises(ValueError, match="radii"):
        build_graph(pos, radii[:-1], box, shift)


def test_edge_labels_and_states():
    links = np.array([[0, 1], [1, 2], [0, 3], [1, 0], [2, 1], [3, 0]])
    pairs = np.array([[1, 2], [0, 1]])
    states = np.array([3, 1], dtype=np.int8)
    np.testing.assert_array_equal(edge_contact_states(links, pairs, states), [1, 3, 0, 1, 3, 0])
    lab = edge_labels(links, pairs, states)
    assert lab.dtype == np.int8
    np.testing.assert_array_equal(lab, [0, 1, 0, 0, 1, 0])
    np.testing.assert_array_equal(edge_labels(links, np.zeros((0, 2)), np.zeros(0)), 0)
    # a frictional contact that is no edge of the graph is an error, unless ignored
    with pytest.raises(ValueError, match="not edges of the graph"):
        edge_labels(links, np.array([[2, 3]]), np.array([2]))
    np.testing.assert_array_equal(
        edge_labels(links, np.array([[2, 3]]), np.array([2]), missing="ignore"), 0)


def test_to_pyg():
    import torch
    pos, radii, box, shift = _random_config(seed=5)
    g = build_graph(pos, radii, box, shift)
    y = np.arange(len(radii)) % 2
    d = to_pyg(g, y=y, strain=0.5)
    assert d.num_nodes == len(radii)
    assert d.x.dtype == torch.float32 and d.edge_attr.dtype == torch.float32
    assert d.edge_index.dtype == torch.int64
    np.testing.assert_array_equal(d.edge_index.numpy(), g.edge_links.T)
    np.testing.assert_array_equal(d.edge_attr.numpy(), g.edges)
    np.testing.assert_array_equal(d.y.numpy(), y)
    assert d.strain == 0.5
    d.validate(raise_on_error=True)


@pytest.mark.parametrize("shift_frac", [0.0, 0.37, 0.91])
def test_half_turn_keeps_every_pair_and_flips_its_separation(shift_frac):
    """The half-turn of a Lees-Edwards configuration (same shift) has the same pairs at the
    same distances with the separations reversed, checked against the brute-force search
    (which applies the Lees-Edwards offset to the pairs across the boundary)."""
    from fcn_env.geometry import half_turn

    pos, radii, box, shift = _random_config(n=60, phi=0.7, seed=7, shift_frac=shift_frac)
    turned = half_turn(pos, box, shift)
    assert np.all((turned >= 0) & (turned < np.asarray(box)))
    ref, dx, dy, r = pairs_reference(pos, radii, box, shift, 0.5)
    ref_t, dx_t, dy_t, r_t = pairs_reference(turned, radii, box, shift, 0.5)
    assert len(ref) > 20 and _as_set(ref) == _as_set(ref_t)
    k = {p: i for i, p in enumerate(map(tuple, ref_t.tolist()))}
    o = np.array([k[tuple(p)] for p in ref.tolist()])
    np.testing.assert_allclose(r_t[o], r, rtol=1e-12)
    np.testing.assert_allclose(dx_t[o], -dx, atol=1e-9)
    np.testing.assert_allclose(dy_t[o], -dy, atol=1e-9)
    # twice is the identity (up to wrapping round-off)
    np.testing.assert_allclose(half_turn(turned, box, shift), pos, atol=1e-9)


def test_half_turn_pair_across_the_boundary():
    from fcn_env.geometry import half_turn

    shift = 4.7
    pos, radii, box = _crossing_config(shift)
    turned = half_turn(pos, box, shift)
    assert (0, 1) in _as_set(pairs_reference(turned, radii, box, shift, 0.5)[0])


# ---------------------------------------------------------------- positions in any image
#: offsets of the whole configuration, in units of the box: +-L/2 and +-L in x and in y
IMAGE_OFFSETS = [(0.5, 0.0), (-0.5, 0.0), (0.0, 0.5), (0.0, -0.5), (1.0, 0.0), (-1.0, 0.0),
                 (0.0, 1.0), (0.0, -1.0), (-0.5, 0.5)]


def _lattice_images(pos, box, shift, rng, k_max=2):
    """Each particle moved by its own Lees-Edwards lattice vector
    (kx Lx + ky shift, ky Ly), |kx|, |ky| <= k_max: the same configuration."""
    k = rng.integers(-k_max, k_max + 1, size=(len(pos), 2))
    return pos + np.stack([k[:, 0] * box[0] + k[:, 1] * shift, k[:, 1] * box[1]], axis=1)


def _assert_same_pairs(got, ref, atol=1e-9):
    pairs, dx, dy, r = got
    np.testing.assert_array_equal(pairs, ref[0])
    np.testing.assert_allclose(dx, ref[1], atol=atol)
    np.testing.assert_allclose(dy, ref[2], atol=atol)
    np.testing.assert_allclose(r, ref[3], atol=atol)


@pytest.mark.parametrize("offset", IMAGE_OFFSETS)
def test_pairs_within_positions_outside_the_box_match_brute_force(offset):
    """Box-centred coordinates (a configuration shifted by half a box) or any other image lose
    no pair: ``pairs_within`` of the shifted positions equals the brute-force search of the
    positions in the box (a nonzero Lees-Edwards shift)."""
    from fcn_env.neighbors import pairs_within

    pos, radii, box, shift = _random_config(n=120, phi=0.75, seed=11, shift_frac=0.37)
    ref = pairs_reference(pos, radii, box, shift, 0.5)
    assert len(ref[0]) > 100
    moved = pos + np.asarray(offset) * np.asarray(box)
    _assert_same_pairs(pairs_within(moved, radii, box, shift, 0.5), ref)
    # every particle in its own periodic image (up to two boxes away), same configuration
    scattered = _lattice_images(pos, box, shift, np.random.default_rng(hash(offset) % 2**32))
    _assert_same_pairs(pairs_within(scattered, radii, box, shift, 0.5), ref)
    # the brute force itself does not depend on the image (it tries every one)
    _assert_same_pairs(pairs_reference(scattered, radii, box, shift, 0.5), ref)


@pytest.mark.parametrize("offset", [(0.5, 0.5), (-1.0, 1.0)])
def test_build_graph_of_positions_outside_the_box_is_the_wrapped_graph(offset):
    from fcn_gnn.graphs import build_features

    pos, radii, box, shift = _random_config(n=80, phi=0.72, seed=12, shift_frac=0.61)
    moved = pos + np.asarray(offset) * np.asarray(box)
    kw = dict(edge_features="paper+gap", node_features="radius+coordination")
    # a translation keeps every pair and separation: the graph of the positions in the box
    g_in = build_graph(pos, radii, box, shift, **kw)
    g_moved = build_graph(moved, radii, box, shift, **kw)
    np.testing.assert_array_equal(g_moved.edge_links, g_in.edge_links)
    np.testing.assert_allclose(g_moved.edges, g_in.edges, atol=1e-5)
    np.testing.assert_array_equal(g_moved.nodes, g_in.nodes)
    # and exactly the graph of the wrapped positions
    from fcn_env.geometry import wrapped_positions

    wrapped = wrapped_positions(moved, box, shift)
    assert np.all((wrapped >= 0) & (wrapped < np.asarray(box)))
    for a, b in zip(g_moved, build_graph(wrapped, radii, box, shift, **kw), strict=True):
        np.testing.assert_array_equal(a, b)
    (gm, om), (gw, ow) = (build_features(p, radii, box, shift, extra_edge_features=("overlap",))
                          for p in (moved, wrapped))
    np.testing.assert_array_equal(gm.edges, gw.edges)
    np.testing.assert_array_equal(om, ow)


def test_wrap_keeps_positions_in_the_box_and_shifts_x_across_y():
    """Wrapping leaves positions in the box unchanged (bit for bit, the largest float below L
    included), brings every other image into [0, L), and a point within round-off below the
    box stays where it is (on the lower edge), not moved by the shift in x."""
    from fcn_env.geometry import wrap_positions

    lx, ly, shift = 10.0, 8.0, 3.25

    def wrap(p):
        p = np.array(p, dtype=np.float64)
        wrap_positions(p, lx, ly, shift)
        return p

    inside = np.array([[0.0, 0.0], [np.nextafter(lx, 0), np.nextafter(ly, 0)], [4.0, 2.5]])
    np.testing.assert_array_equal(wrap(inside), inside)
    w = wrap([[4.0, 2.5 + ly], [4.0, 2.5 - 3 * ly], [4.0 - 7 * lx, 2.5], [1.0, -5e-324],
              [-5e-324, 1.0]])
    np.testing.assert_allclose(w[:3], [[4.0 - shift, 2.5], [(4.0 + 3 * shift) % lx, 2.5],
                                       [4.0, 2.5]], atol=1e-12)
    assert np.all((w >= 0) & (w < [lx, ly]))
    # (1, -tiny) is within round-off of (1, 0) on the lower edge (its image at the top,
    # (1 + shift, ly - tiny), rounds onto ly): not (1 + shift, 0), a shift away
    np.testing.assert_array_equal(w[3], [1.0, 0.0])
    np.testing.assert_array_equal(w[4], [0.0, 1.0])
    np.testing.assert_array_equal(wrap(w), w)  # idempotent
    from fcn_env.geometry import wrapped_positions  # the copying form, same numbers

    np.testing.assert_array_equal(wrapped_positions(inside, (lx, ly), shift), inside)


def test_non_finite_positions_or_shift_and_small_boxes_are_refused():
    from fcn_env.neighbors import pairs_within

    pos, radii, box, shift = _random_config(seed=13)
    bad = pos.copy()
    bad[3] = [np.nan, 1.0]
    for f in (pairs_within, pairs_reference):
        with pytest.raises(ValueError, match=r"positions contain NaN or inf: 1 of 40 .*"
                                             r"particle 3"):
            f(bad, radii, box, shift, 0.5)
    for s in (np.nan, np.inf, -np.inf):
        with pytest.raises(ValueError, match=r"shift=(nan|inf|-inf) is invalid: must be a "
                                             "finite number"):
            build_graph(pos, radii, box, s)
        with pytest.raises(ValueError, match="shift="):
            pairs_within(pos, radii, box, s, 0.5)
    # the cut-off of max_gap 0.5 with a_max 1.4 is 3.5: a box of 6.9 x 20 is too small
    with pytest.raises(ValueError, match=r"box 6\.9 x 20 is smaller than twice the graph "
                                         r"cut-off 2 \* 3\.5 = 7"):
        build_graph(pos[:2] % 6.9, radii[:2] * 0 + 1.4, (6.9, 20.0), 0.0, max_gap=0.5)
    with pytest.raises(ValueError, match="smaller than twice the graph cut-off"):
        pairs_within(pos[:2] % 6.9, radii[:2] * 0 + 1.4, (20.0, 6.9), 0.0, 0.5)
    g = build_graph(pos[:2] % 7.0, radii[:2] * 0 + 1.4, (7.0, 7.0), 0.0)  # exactly twice: ok
    assert g.nodes.shape == (2, 1)


def test_graph_spec_is_checked_once_and_builds_the_graph_of_build_graph():
    from fcn_env.graph import GraphSpec

    pos, radii, box, shift = _random_config(n=60, phi=0.7, seed=4)
    spec = GraphSpec("radius+coordination", "paper+xi", max_gap=0.3)
    assert spec.max_gap == 0.3 and isinstance(spec.max_gap, float) and spec.noise == 0.0
    got = spec.build(pos, radii, box, shift)
    want = build_graph(pos, radii, box, shift, max_gap=0.3, node_features="radius+coordination",
                       edge_features="paper+xi")
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)
    assert spec.names() == (("radius", "coordination"), EDGE_FEATURES["paper+xi"])
    np.testing.assert_array_equal(spec.observed(pos, box, shift, None), pos)  # no noise: a copy
    noisy = GraphSpec(noise=0.05).observed(pos, box, shift, np.random.default_rng(1))
    assert noisy.shape == pos.shape and not np.array_equal(noisy, pos)
    for kw, msg in ((dict(node_features="nope"), "node_features='nope' is invalid: allowed"),
                    (dict(edge_features="x"), "edge_features='x' is invalid: allowed"),
                    (dict(max_gap=0), "max_gap=0 is invalid"),
                    (dict(max_gap="a"), "max_gap='a' is invalid"),
                    (dict(noise=-1.0), "noise=-1.0 is invalid: must be a finite number >= 0")):
        with pytest.raises(ValueError, match=msg):
            GraphSpec(**kw)


def test_input_spec_reads_and_writes_the_stored_graph_kwargs():
    import json
    from pathlib import Path

    from fcn_gnn.graphs import GRAPH_DEFAULTS, InputSpec, build_features

    root = Path(__file__).resolve().parents[1]
    stored = [json.loads(p.read_text())["graph_kwargs"] for p in root.glob("results/**/model.json")]
    assert stored
    for gk in stored:  # every committed model folder's form round-trips exactly
        spec = InputSpec.from_kwargs(gk)
        assert spec.kwargs() == gk and list(spec.kwargs()) == list(GRAPH_DEFAULTS)
        assert json.dumps(spec.kwargs()) == json.dumps(gk)
    assert InputSpec.from_kwargs({"noise_seed": 3, "progress": False}) == InputSpec()
    spec = InputSpec(extra_edge_features=["overlap"])
    assert spec.extra_edge_features == ("overlap",) and spec.dims() == (1, 6)
    pos, radii, box, shift = _random_config(n=60, phi=0.7, seed=5)
    g, ov = spec.build(pos, radii, box, shift)
    g2, ov2 = build_features(pos, radii, box, shift, extra_edge_features=("overlap",))
    for a, b in zip(g, g2, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ov, ov2)
    with pytest.raises(ValueError, match=r"unknown graph_kwargs key\(s\) \['bogus'\]"):
        InputSpec.from_kwargs({"bogus": 1})
    with pytest.raises(ValueError, match=r"graph_kwargs\.max_gap=-1 is invalid"):
        InputSpec.from_kwargs({"max_gap": -1})
    with pytest.raises(ValueError, match="extra_edge_features entry 'gap2' is not supported"):
        InputSpec(extra_edge_features=("gap2",))
    with pytest.raises(ValueError, match="overlap_scale=0 is invalid"):
        InputSpec(overlap_scale=0)
    with pytest.raises(TypeError, match="graph_kwargs must be a dict"):
        InputSpec.from_kwargs([("max_gap", 0.5)])
