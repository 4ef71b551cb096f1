"""Grain-grain contacts, their contact areas (the paper's Fig. 5) and the coordination number."""

from __future__ import annotations

import numpy as np
import pandas as pd

from .pairs import interacting_pairs
from .run_folder import load_run

#: Default contact distance [sigma]: 1.1 x the LJ minimum 2^(1/6) sigma, past thermal rattling
#: (kT = 0.026 epsilon) but well inside the 2.5 sigma cutoff.
CONTACT_DISTANCE = 1.1 * 2.0 ** (1.0 / 6.0)


def grain_contacts(positions, box, n_beads: int, contact_distance: float = CONTACT_DISTANCE):
    """Pairs of distinct grains with at least one bead pair closer than ``contact_distance`` [sigma].

    Returns
    -------
    ndarray of int, shape (n_contacts, 2)
        Grain pairs (I < J).
    """
    _, _, lo, hi = _touching_beads(positions, box, n_beads, contact_distance)
    pairs = np.stack([lo, hi], axis=1)
    return np.unique(pairs, axis=0) if len(pairs) else pairs.reshape(0, 2)


def _touching_beads(positions, box, n_beads: int, contact_distance: float):
    """Bead pairs (i, j) of two distinct grains closer than ``contact_distance`` [sigma], with their
    grains (I, J) ordered I < J: four int arrays of one length."""
    i, j, _ = interacting_pairs(np.asarray(positions, dtype=float), box, contact_distance)
    gi, gj = i // n_beads, j // n_beads
    keep = gi != gj
    i, j, gi, gj = i[keep], j[keep], gi[keep], gj[keep]
    return i, j, np.minimum(gi, gj), np.maximum(gi, gj)


def coordination_number(contacts, n_grains: int) -> float:
    """Mean contacts per grain (dimensionless): 2 n_contacts / n_grains (``contacts``: one row per
    touching grain pair, :func:`grain_contacts` or :func:`contact_areas`)."""
    return 2.0 * len(contacts) / n_grains


def bead_area(bond_length: float = 1.0) -> float:
    """Surface area [sigma^2] one bead of a grain stands for: the FCC volume per site, b^3 / sqrt(2)
    for nearest-neighbour distance ``bond_length`` b [sigma], to the power 2/3 (0.794 sigma^2 at b = 1)."""
    return float((bond_length ** 3 / np.sqrt(2.0)) ** (2.0 / 3.0))


#: Columns of :func:`contact_areas` (one row per touching grain pair).
AREA_COLUMNS = ["grain_i", "grain_j", "beads_i", "beads_j", "contact_area [sigma^2]"]


def contact_areas(positions, box, n_beads: int, contact_distance: float = CONTACT_DISTANCE,
                  bond_length: float = 1.0) -> pd.DataFrame:
    """Contact patch of every touching grain pair.

    The patch of grain I on grain J is its beads closer than ``contact_distance`` [sigma] to a bead of
    J (minimum image; a pair touching through two images has one patch of both). Contact area
    [sigma^2] = the mean of the two patches' bead counts x :func:`bead_area`: the area of the
    interface that the touching surface beads of either side cover.

    Parameters: ``positions`` (n, 3) [sigma], ``box`` (3,) or (3, 3) [sigma], ``n_beads`` beads per
    grain. Returns a DataFrame with :data:`AREA_COLUMNS` (grain_i < grain_j), empty if none touch.
    """
    i, j, lo, hi = _touching_beads(positions, box, n_beads, contact_distance)
    if not len(i):
        return pd.DataFrame(columns=AREA_COLUMNS)
    # every contact bead with the pair it belongs to: (pair I<J, bead), counted once per pair
    beads = pd.DataFrame({"grain_i": np.concatenate([lo, lo]), "grain_j": np.concatenate([hi, hi]),
                          "bead": np.concatenate([i, j])}).drop_duplicates()
    side_i = beads["bead"] // n_beads == beads["grain_i"]
    counts = beads.assign(side_i=side_i).groupby(["grain_i", "grain_j"])["side_i"].agg(["sum", "count"])
    out = pd.DataFrame({"grain_i": counts.index.get_level_values(0), "grain_j": counts.index.get_level_values(1),
                        "beads_i": counts["sum"].to_numpy(int),
                        "beads_j": (counts["count"] - counts["sum"]).to_numpy(int)})
    out["contact_area [sigma^2]"] = 0.5 * (out["beads_i"] + out["beads_j"]) * bead_area(bond_length)
    return out.reset_index(drop=True)


def contact_area_summary(areas: pd.DataFrame, n_grains: int, sigma_mm: float | None = None) -> dict:
    """Mean contact area per touching pair and total contact area per grain (each pair counts for both
    of its grains) [sigma^2], and in [mm^2] where ``sigma_mm`` (the length unit [mm]) is given."""
    a = areas["contact_area [sigma^2]"].to_numpy(float)
    out = {"n_contacts": int(len(a)), "contact_area_per_pair [sigma^2]": float(a.mean()) if len(a) else 0.0,
           "contact_area_per_grain [sigma^2]": float(2.0 * a.sum() / n_grains)}
    if sigma_mm is not None:
        for k in ("pair", "grain"):
            out[f"contact_area_per_{k} [mm^2]"] = out[f"contact_area_per_{k} [sigma^2]"] * sigma_mm ** 2
    return out


def run_contact_areas(run_dir, sigma_mm: float | None = None, bond_length: float = 1.0) -> pd.DataFrame:
    """Per frame of a run folder (trajectory.h5 and frames.csv): strain, contacts and contact areas
    (:func:`contact_area_summary`); the grains are the trajectory's residues (a stacked frame's copies
    included)."""
    traj, frames = load_run(run_dir)
    sizes = {r.n_atoms for r in traj.topology.residues}
    if len(sizes) != 1:
        raise ValueError(f"{run_dir}: grains of different sizes {sorted(sizes)} in the trajectory")
    n_beads, n_grains = sizes.pop(), traj.topology.n_residues
    rows = []
    for k in range(min(traj.n_frames, len(frames))):
        a = contact_areas(traj.xyz[k].astype(float), traj.unitcell_lengths[k].astype(float), n_beads,
                          bond_length=bond_length)
        rows.append({"step": int(frames["step"].iloc[k]), "strain": float(frames["strain"].iloc[k]),
                     **contact_area_summary(a, n_grains, sigma_mm)})
    return pd.DataFrame(rows)
