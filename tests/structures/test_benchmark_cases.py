"""The four vRTHS benchmark cases against Silva et al. 2020."""

import numpy as np
import pytest
import scipy.linalg

from rths.structures.benchmark import VRTHS_KR, structure_from_spec, vrths_case

PUBLISHED_HZ = [3.61, 16.00, 38.09]  # cases 1 and 4 (Silva et al. 2020)
TABLE = {1: (1000, 0.05), 2: (1100, 0.04), 3: (1300, 0.03), 4: (1000, 0.03)}


@pytest.mark.parametrize("n", [1, 4])
def test_published_natural_frequencies(n):
    f, _ = vrths_case(n).reference.modes()
    np.testing.assert_allclose(f, PUBLISHED_HZ, atol=0.005)


@pytest.mark.parametrize("n", [2, 3])
def test_frequencies_scale_with_mass(n):
    # Same K, M = m I: f scales with 1/sqrt(m) against case 1 (independent eigensolve).
    m = TABLE[n][0]
    w2 = scipy.linalg.eigvalsh(VRTHS_KR) / m
    np.testing.assert_allclose(vrths_case(n).reference.modes()[0], np.sqrt(w2) / (2 * np.pi),
                               rtol=1e-10)


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_table_and_modal_damping(n):
    c = vrths_case(n)
    m, zeta = TABLE[n]
    assert (c.case, c.floor_mass, c.zeta) == (n, m, zeta)
    ref = c.reference
    np.testing.assert_array_equal(ref.M, m * np.eye(3))
    np.testing.assert_array_equal(ref.K, VRTHS_KR)
    f, phi = ref.modes()
    w = 2 * np.pi * f
    modal_C = phi.T @ ref.C @ phi
    np.testing.assert_allclose(modal_C, np.diag(2 * zeta * w), atol=1e-9 * np.abs(modal_C).max())


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_partition_at_floor_one(n):
    c = vrths_case(n)
    me, ke = 29.13, 1.19e6
    ce = 2 * 0.0097 * np.sqrt(me * ke)
    assert (c.me, c.ke) == (me, ke)
    assert c.ce == pytest.approx(ce, rel=1e-14) and c.ce == pytest.approx(114.2, abs=0.05)
    p = c.partition
    assert p.exp_dofs == (0,)
    np.testing.assert_array_equal(p.experimental.M, np.diag([me, 0, 0]))
    np.testing.assert_array_equal(p.experimental.C, np.diag([ce, 0, 0]))
    np.testing.assert_array_equal(p.experimental.K, np.diag([ke, 0, 0]))
    for a in "MCK":
        np.testing.assert_allclose(getattr(p.numerical, a) + getattr(p.experimental, a),
                                   getattr(p.reference, a), rtol=1e-13)
    np.testing.assert_array_equal(c.Gamma, [[1.0], [0.0], [0.0]])
    np.testing.assert_array_equal(c.iota, np.ones(3))
    np.testing.assert_array_equal(c.Bp, -c.floor_mass * np.ones((3, 1)))
    np.testing.assert_allclose(c.load([0.0, 1.5]), [[0, 0, 0], [-1.5 * c.floor_mass] * 3])


def test_perturbed_specimen_stiffness():
    c = vrths_case(1, ke=1.25e6)
    assert c.partition.experimental.K[0, 0] == 1.25e6
    assert c.ce == pytest.approx(2 * 0.0097 * np.sqrt(29.13 * 1.25e6))


def test_structure_from_spec():
    assert structure_from_spec("vrths:3").case == 3
    assert structure_from_spec(" VRTHS:2 ").name == "vrths:2"
    for bad in ["vrths:5", "vrths", "frame:1", "vrths:x", ""]:
        with pytest.raises(ValueError, match="use vrths:1, vrths:2, vrths:3 or vrths:4"):
            structure_from_spec(bad)
    with pytest.raises(ValueError, match="one of 1, 2, 3, 4"):
        vrths_case(0)
