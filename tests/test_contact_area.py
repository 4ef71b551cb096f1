"""Contact areas between grains (the paper's Fig. 5): an analytic two-slab contact, the per-frame
report of a run against the independent contact count, and the moulding rows."""

import numpy as np
import pandas as pd
import pytest

from riceomm.analysis.contacts import (CONTACT_DISTANCE, bead_area, contact_area_summary, contact_areas,
                                       grain_contacts)


def slab(nx: int, ny: int, z0: float, layers: int = 2) -> np.ndarray:
    """A square lattice of beads (spacing 1 sigma) in ``layers`` planes from z0 upwards."""
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(layers), indexing="ij"), -1).reshape(-1, 3)
    return g.astype(float) + [0.0, 0.0, z0]


def test_two_flat_grains_face_to_face_touch_over_the_facing_layer():
    """Two 3x3x2 slabs 1.0 sigma apart (facing layers; diagonal neighbours at sqrt 2 > the contact
    distance 1.23): 9 beads on each side touch, the area is 9 bead areas; pulled 2 sigma apart, none."""
    a, b = slab(3, 3, 0.0), slab(3, 3, 2.0)  # a's top layer at z = 1, b's bottom at z = 2
    box = np.array([30.0, 30.0, 30.0])
    t = contact_areas(np.vstack([a, b]) + 10, box, n_beads=18)
    assert len(t) == 1 and (t["beads_i"].iloc[0], t["beads_j"].iloc[0]) == (9, 9)
    assert t["contact_area [sigma^2]"].iloc[0] == pytest.approx(9 * bead_area())
    assert bead_area() == pytest.approx((1 / np.sqrt(2)) ** (2 / 3))  # FCC volume per site^(2/3)
    assert contact_areas(np.vstack([a, b + [0, 0, 2.0]]) + 10, box, n_beads=18).empty
    # a 2x3 patch on one side and a 3x3 slab: 6 and 6 beads
    t2 = contact_areas(np.vstack([slab(2, 3, -1.0, 3), b]) + 10, box, n_beads=18)  # top layer at z = 1
    assert t2[["beads_i", "beads_j"]].iloc[0].tolist() == [6, 6]
    s = contact_area_summary(t, n_grains=2, sigma_mm=0.5)
    assert s["contact_area_per_grain [sigma^2]"] == pytest.approx(9 * bead_area())  # one pair, two grains
    assert s["contact_area_per_pair [mm^2]"] == pytest.approx(9 * bead_area() * 0.25)


def test_the_per_frame_areas_of_a_run_count_the_same_contacts_as_its_frames(tmp_path, capsys):
    """`python -m riceomm contacts RUN`: a row per frame whose contact count equals frames.csv's
    (counted by grain_contacts, another code path), areas positive; not a run folder: exit 2."""
    from riceomm.cli import main
    from riceomm.protocols import compression as C
    from tests.test_run import small_config

    out = tmp_path / "run"
    frames = C.run_compression(small_config(), out, packing_cache=tmp_path / "cache", log=lambda *a: None,
                               progress=False)
    assert main(["contacts", str(out)]) == 0
    got = pd.read_csv(out / "contact_areas.csv")
    assert got["n_contacts"].tolist() == frames["n_contacts"].tolist()
    assert (got["contact_area_per_pair [mm^2]"] > 0).all()
    assert (got["contact_area_per_pair [sigma^2]"] >= bead_area()).all()  # at least one bead each side
    assert "mm^2 per pair" in capsys.readouterr().out
    assert main(["contacts", str(tmp_path)]) == 2


def test_grain_contacts_and_contact_areas_agree_on_which_pairs_touch():
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 8, (4 * 20, 3))
    box = np.array([8.0, 8.0, 8.0])
    pairs = grain_contacts(x, box, 20, CONTACT_DISTANCE)
    t = contact_areas(x, box, 20)
    assert sorted(map(tuple, pairs.tolist())) == sorted(zip(t["grain_i"], t["grain_j"]))
