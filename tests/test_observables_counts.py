"""Values of the coordination observables (``Z``, ``Z_mu``, ``Z_nr``, ``Z_mu_nr``,
``frictional_fraction``, node and edge labels) on small configurations placed by hand, against
counts done by hand (validation: the expected numbers are written out below, not recomputed by
the code under test).

The scene (box 40 x 40 a, radii 1 except particle 6 with 1.4, kn = 1000, critical load F0 = 1,
mu_s = 0.5, no flow).  With the LF-DEM law a contact's normal force is ``kn * abar * overlap``,
so an overlap of 1e-2 a (force 10 or 12 F0) is frictional (above the critical load: state 2,
sticking, since every stretch starts at 0) and an overlap of 2e-4 a (force 0.2 or 0.24 F0) is
frictionless (state 1).  Contacts, F frictional and f frictionless:

====================  ====================================================================
particles             contacts
====================  ====================================================================
star 0; 1, 2, 3       0-1 F, 0-2 F (satellites 120 degrees apart), 0-3 f
4, 5                  4-5 F across the x boundary
6 (a = 1.4); 7, 8     6-7 f, 6-8 F
9, 10                 no contact: gap 0.05 a (a lubrication pair, not a contact)
triangle 11, 12, 13   11-12 F, 11-13 F, 12-13 F; 11-14 f; 13-15 F
16, 17                16-17 F across the y boundary, through the Lees-Edwards image
====================  ====================================================================

Hand count: N = 18, 12 contacts, 9 frictional.  Contacts per particle zc = 3 (0), 2 (6, 12),
3 (11, 13), 1 for 1-5, 7, 8, 14-17, 0 for 9 and 10 (sum 24); frictional zf = 2 (0, 11, 12),
3 (13), 1 for 1, 2, 4, 5, 6, 8, 15, 16, 17 (sum 18).  Non-rattlers (zf >= 2, one pass): 0, 11,
12, 13; particle 6 has two contacts but one frictional, so it is a rattler, and 0 stays a
non-rattler though its frictional partners are rattlers (no iterated removal).  So
Z = 24/18, Z_mu = 18/18, Z_nr = (3+3+2+3)/4 = 11/4, Z_mu_nr = (2+2+2+3)/4 = 9/4,
frictional fraction 9/12.
"""

import numpy as np
import pytest

from fcn_env import SimConfig, Simulator
from fcn_env.observables import coordination

BOX = (40.0, 40.0)
FRIC, FRICTIONLESS = 1e-2, 2e-4  # overlaps (a): force 10 F0 and 0.2 F0 for abar = 1
N = 18
#: hand-made contact list: (i, j, frictional)
CONTACTS = [(0, 1, True), (0, 2, True), (0, 3, False), (4, 5, True), (6, 7, False),
            (6, 8, True), (11, 12, True), (11, 13, True), (12, 13, True), (11, 14, False),
            (13, 15, True), (16, 17, True)]
#: the hand count of the module docstring
HAND = {"Z": 24 / 18, "Z_mu": 18 / 18, "Z_nr": 11 / 4, "Z_mu_nr": 9 / 4,
        "frictional_fraction": 9 / 12}
LABELLED = {0, 1, 2, 4, 5, 6, 8, 11, 12, 13, 15, 16, 17}  # at least one frictional contact
STRAIN = 0.3  # Lees-Edwards shift 0.3 * 40 = 12 a


def _at(p, d, angle_deg):
    """The point at distance ``d`` from ``p`` in direction ``angle_deg`` (degrees)."""
    t = np.deg2rad(angle_deg)
    return np.asarray(p, float) + d * np.array([np.cos(t), np.sin(t)])


def scene():
    """(positions (N, 2), radii (N,)) of the hand-made scene; positions may lie outside the box
    (``Simulator.from_arrays`` wraps them with the offset of ``STRAIN``)."""
    radii = np.ones(N)
    radii[6] = 1.4
    pos = np.zeros((N, 2))
    pos[0] = (10.0, 10.0)
    pos[1] = _at(pos[0], 2 - FRIC, 0)
    pos[2] = _at(pos[0], 2 - FRIC, 120)
    pos[3] = _at(pos[0], 2 - FRICTIONLESS, 240)
    pos[4] = (0.5, 30.0)
    pos[5] = _at(pos[4], 2 - FRIC, 180)  # x = -1.49: re-enters at x = 38.51
    pos[6] = (20.0, 10.0)
    pos[7] = _at(pos[6], 2.4 - FRICTIONLESS, 0)
    pos[8] = _at(pos[6], 2.4 - FRIC, 180)
    pos[9] = (20.0, 20.0)
    pos[10] = _at(pos[9], 2.05, 0)
    pos[11] = (10.0, 30.0)
    pos[12] = _at(pos[11], 2 - FRIC, 0)
    pos[13] = _at(pos[11], 2 - FRIC, 60)
    pos[14] = _at(pos[11], 2 - FRICTIONLESS, 180)
    pos[15] = _at(pos[13], 2 - FRIC, 90)  # outward from the triangle
    pos[16] = (30.0, 0.5)
    pos[17] = _at(pos[16], 2 - FRIC, 270)  # y = -1.49: re-enters at y = 38.51, x + shift
    return pos, radii


def _config():
    return SimConfig(n_particles=N, phi=0.1, control="rate", shear_rate=0.0, mu_s=0.5,
                     critical_load=1.0, kn=1000.0)


def _hand_pairs_states():
    pairs = np.array([(i, j) for i, j, _ in CONTACTS])
    states = np.array([2 if f else 1 for _, _, f in CONTACTS], np.int8)
    return pairs, states


def _check(values, labels):
    for key, want in HAND.items():
        assert values[key] == pytest.approx(want, rel=1e-12), key
    np.testing.assert_array_equal(np.nonzero(labels)[0], sorted(LABELLED))


def test_coordination_of_the_hand_contact_list():
    """``observables.coordination`` on the hand list (states 2 = sticking, 1 = frictionless);
    a sliding contact (state 3) counts as frictional like a sticking one."""
    pairs, states = _hand_pairs_states()
    c = coordination(N, pairs, states)
    _check(c, c["node_labels"])
    np.testing.assert_array_equal(c["edge_labels"], [f for _, _, f in CONTACTS])
    sliding = np.where(states == 2, 3, states).astype(np.int8)
    c3 = coordination(N, pairs, sliding)
    for key in HAND:
        assert c3[key] == c[key], key
    # no contact at all: zeros, not a division by zero
    c0 = coordination(N, np.zeros((0, 2), int), np.zeros(0, np.int8))
    assert c0["Z"] == c0["Z_mu"] == c0["Z_nr"] == c0["Z_mu_nr"] == c0["frictional_fraction"] == 0
    assert not c0["node_labels"].any()


def test_simulator_counts_the_hand_placed_contacts():
    """From positions only: the simulator finds exactly the hand list (through both periodic
    boundaries, the y one with a Lees-Edwards shift of 12 a), classifies each contact by the
    critical load, and reports the hand-counted observables from ``observe()`` and in the
    rheology log of its first step."""
    pos, radii = scene()
    sim = Simulator.from_arrays(_config(), pos, radii, BOX, strain=STRAIN)
    assert sim.shift == pytest.approx(12.0)
    obs = sim.observe()
    found = {(int(i), int(j)): int(s)
             for (i, j), s in zip(obs.contact_pairs, obs.contact_states, strict=True)}
    assert found == {(i, j): (2 if f else 1) for i, j, f in CONTACTS}
    _check({k: obs[k] for k in HAND}, obs.node_labels)
    np.testing.assert_array_equal(obs.edge_labels, obs.contact_states >= 2)
    sim.step()
    rh = sim.rheology()
    assert rh["Z"][-1] == pytest.approx(HAND["Z"], rel=1e-12)
    assert rh["Z_mu"][-1] == pytest.approx(HAND["Z_mu"], rel=1e-12)
