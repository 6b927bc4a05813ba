"""The block form of the contact response matrices against the dense reference: `part_responses`
(dense blocks per independent part) equals `responses` (one n_rows x n_rows matrix) entry for entry,
and the submatrices the solver takes of it (a whole part, rows inside one part, rows of several
parts, several matrices sharing one layout) equal the dense submatrices."""
from __future__ import annotations

import numpy as np

from modaldef.contact.constraint import problem
from modaldef.contact.rows import PartMatrix, linearize, part_responses, responses
from modaldef.runtime import Scene

from .helpers import box, scene


def _resting_problem():
    # boxes 0 and 1 0.5 mm apart (within the contact margin) on the ground (one part), box 2 alone on the ground (another)
    bodies = [box([0.0, 0.0, 0.1]), box([0.2005, 0.0, 0.1]), box([0.8, 0.0, 0.1])]
    sc = Scene.from_dict(scene(bodies, friction=0.5))
    sc.step(3)
    contacts = sc.info.contacts
    prob = problem(contacts, sc.world.joint_rows)
    return sc, prob


def test_part_blocks_equal_the_dense_response_and_its_submatrices():
    sc, prob = _resting_problem()
    assert len(prob.parts) == 2                               # the setup has what the test needs
    lin = linearize(sc.bodies, sc.state, prob.rows)
    coefs = [(1.0, 1.0, 1.0), (0.5e-6, 0.5e-6, 0.3e-6)]
    dense = responses(sc.bodies, lin, coefs)
    blocks = part_responses(sc.bodies, lin, coefs, prob.part_rows(), prob.part_index())
    for D, P in zip(dense, blocks):
        np.testing.assert_allclose(P.dense(), D, rtol=1e-13, atol=1e-13 * np.abs(D).max())
        x = np.random.default_rng(0).standard_normal(len(prob.rows))
        np.testing.assert_allclose(P @ x, D @ x, rtol=1e-12, atol=1e-12 * np.abs(D @ x).max())
    whole = prob.part(0)[0]
    inside = whole[::2]
    both = np.sort(np.concatenate([prob.part(0)[0][:3], prob.part(1)[0][:4]]))
    for rows in (whole, inside, both):
        for D, P in zip(dense, blocks):
            np.testing.assert_array_equal(P.sub(rows), D[np.ix_(rows, rows)])
        for D, S in zip(dense, PartMatrix.subs(blocks + [None], rows)[:2]):
            np.testing.assert_array_equal(S, D[np.ix_(rows, rows)])
    assert not P.sub(whole).flags.writeable                  # the whole-block view is read-only
