"""modaldef against CalculiX (ccx, C3D4): the same mesh, materials and fixed nodes must give the
same eigenvalues.  C3D4 integrates mass at one point, so precompute runs with mass='onepoint';
then the two agree to round-off (the bar here is 1e-6 relative on the first 20).

ccx missing fails these tests (install calculix-ccx) unless MODALDEF_SKIP_CALCULIX=1.
"""
from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

import modaldef
from modaldef.export import CalculixError, calculix_eigenvalues, read_eigenvalues, write_inp

N_MODES = 20
REL_TOL = 1e-6
CLAMP_X0 = [(-1.0, -1.0, -1.0, 1e-9, 2.0, 2.0)]  # the x = 0 face

CASES = {
    "clamped_beam": dict(source="beam:1,0.1,0.1:12", fix_box=CLAMP_X0),
    "clamped_box": dict(source="box:1,1,1:4,4,4", fix_box=CLAMP_X0),
    "free_box": dict(source="box:1,0.6,0.4:5,3,2"),
    "free_sphere": dict(source="sphere:0.5:4"),
    "two_materials": dict(source="box:1,0.4,0.4:6,2,2", fix_box=CLAMP_X0,
                          materials={"region": [{"box": [0.5, -1, -1, 2, 2, 2], "young": 2e7,
                                                 "poisson": 0.2, "density": 3000.0}]}),
}


def require_ccx() -> str:
    """The ccx path; a missing ccx fails the test (not a silent skip) unless MODALDEF_SKIP_CALCULIX=1."""
    exe = shutil.which("ccx")
    if exe is None:
        if os.environ.get("MODALDEF_SKIP_CALCULIX") == "1":
            pytest.skip("ccx not on PATH and MODALDEF_SKIP_CALCULIX=1")
        pytest.fail("CalculiX 'ccx' is not on PATH: install calculix-ccx (apt-get install calculix-ccx), "
                    "or set MODALDEF_SKIP_CALCULIX=1 to skip the CalculiX comparisons")
    return exe


def _precompute(case: dict, mass: str = "onepoint") -> modaldef.ModalModel:
    c = dict(case)
    return modaldef.precompute(c.pop("source"), young=1e6, poisson=0.3, density=1000.0, mass=mass,
                               modes=N_MODES, min_resolution=None, max_force=None, **c)


def _max_rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.abs(b)))


@pytest.mark.calculix
@pytest.mark.parametrize("name", list(CASES))
def test_eigenvalues_match_calculix(name, tmp_path):
    require_ccx()
    model = _precompute(CASES[name])
    assert model.n_modes == N_MODES
    if name == "two_materials":
        assert len(np.unique(model.tet_young)) == 2
    lam_ccx = calculix_eigenvalues(model, N_MODES, tmp_path)
    err = _max_rel(model.eigenvalues, lam_ccx)
    print(f"{name}: {model.n_nodes} nodes, {model.n_tets} tets, {model.n_rigid_modes} rigid modes; "
          f"max relative eigenvalue error vs CalculiX over {N_MODES} modes: {err:.2e}")
    assert err < REL_TOL, f"{name}: modaldef and CalculiX eigenvalues differ by {err:.2e} relative"


@pytest.mark.calculix
def test_consistent_mass_differs_from_calculix(tmp_path):
    """The comparison discriminates: the consistent mass rule is not C3D4's, and shows."""
    require_ccx()
    model = _precompute(CASES["clamped_beam"], mass="consistent")
    err = _max_rel(model.eigenvalues, calculix_eigenvalues(model, N_MODES, tmp_path))
    assert err > 1e-3


@pytest.mark.calculix
def test_inverted_tets_are_reordered(tmp_path):
    """Negatively oriented input tets are written in C3D4's order (ccx rejects them otherwise)."""
    require_ccx()
    model = _precompute(CASES["free_box"])
    tets = model.tets.copy()
    tets[::3, [1, 2]] = tets[::3, [2, 1]]
    lam = calculix_eigenvalues((model.rest_positions, tets), N_MODES, tmp_path, young=1e6, poisson=0.3,
                               density=1000.0)
    assert _max_rel(model.eigenvalues, lam) < REL_TOL


def test_write_inp_groups_materials_and_fixes_nodes(tmp_path):
    nodes = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], float)
    tets = np.array([[0, 1, 2, 3], [1, 2, 3, 4], [0, 2, 1, 3]])  # the last one negatively oriented
    young = np.array([1e6, 2e6, 1e6])
    deck = write_inp(tmp_path / "job.inp", nodes, tets, young, 0.3, 1000.0, [0, 3], n_modes=4)
    text = deck.read_text()
    assert text.count("*MATERIAL") == 2 and text.count("*SOLID SECTION") == 2
    assert text.count("*ELEMENT, TYPE=C3D4") == 2
    assert "\n1, 1, 2, 3, 4\n" in text and "\n3, 1, 2, 3, 4\n" in text  # reordered to positive
    assert "*BOUNDARY\n1, 1, 3\n4, 1, 3\n" in text
    assert "*FREQUENCY, STORAGE=YES\n4\n" in text  # anchored: no rigid modes added
    free = write_inp(tmp_path / "free.inp", nodes, tets, 1e6, 0.3, 1000.0, (), n_modes=4).read_text()
    assert "*BOUNDARY" not in free and "*FREQUENCY, STORAGE=YES\n10\n" in free  # 4 + 6 rigid


def test_read_eigenvalues_dat_table(tmp_path):
    dat = tmp_path / "job.dat"
    dat.write_text("""
     E I G E N V A L U E   O U T P U T

 MODE NO    EIGENVALUE                       FREQUENCY
                                     REAL PART            IMAGINARY PART
                           (RAD/TIME)      (CYCLES/TIME     (RAD/TIME)

      1  -0.1200000E-07   0.0000000E+00   0.0000000E+00   0.0000000E+00
      2   0.3293352E+02   0.5738773E+01   0.9133541E+00   0.0000000E+00
      3   0.5931751E+02   0.7701786E+01   0.1225777E+01   0.0000000E+00

     P A R T I C I P A T I O N   F A C T O R S

MODE NO.   X-COMPONENT
      1   0.0000000E+00
""")
    np.testing.assert_array_equal(read_eigenvalues(dat), [-1.2e-8, 32.93352, 59.31751])
    np.testing.assert_array_equal(read_eigenvalues(dat, n_rigid=1), [32.93352, 59.31751])
    with pytest.raises(CalculixError, match="fewer than"):
        read_eigenvalues(dat, n_rigid=4)
    (tmp_path / "empty.dat").write_text("nothing here\n")
    with pytest.raises(CalculixError, match="no 'E I G E N"):
        read_eigenvalues(tmp_path / "empty.dat")


def test_missing_ccx_says_how_to_install(tmp_path):
    with pytest.raises(CalculixError, match="calculix-ccx"):
        calculix_eigenvalues((np.eye(4, 3), np.array([[3, 0, 1, 2]])), 1, tmp_path, young=1e6, poisson=0.3,
                             density=1e3, executable="ccx-not-installed-here")
