"""Cross-sections of a simulated packing, the picture of the paper's Fig. 12 (X-ray CT slices).

A slice at height z0 [sigma] keeps the beads whose centres lie within ``half_thickness`` of the plane
(periodic in z) and draws each as a disc of the radius of its cut through a bead sphere of diameter
``bead_diameter`` [sigma] (2^(1/6) sigma, the contact distance), coloured by grain; what stays white
is pore. ``porosity`` is the white fraction of the slice (a pixel raster of ``pixels`` per edge).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .run_folder import load_run

BEAD_DIAMETER = 2 ** (1 / 6)  # sigma


def slice_discs(positions: np.ndarray, grains: np.ndarray, box: np.ndarray, z0: float,
                bead_diameter: float = BEAD_DIAMETER) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discs of the beads cut by the plane z = z0: centres (m, 2) [sigma] wrapped into the box,
    radii (m,) [sigma] and grain index (m,). positions (n, 3) [sigma], grains (n,), box (3,) [sigma]."""
    R = bead_diameter / 2
    w = positions - np.floor(positions / box) * box
    dz = (w[:, 2] - z0 + box[2] / 2) % box[2] - box[2] / 2
    cut = np.abs(dz) < R
    r = np.sqrt(np.maximum(R * R - dz[cut] ** 2, 0.0))
    return w[cut, :2], r, grains[cut]


def porosity(centres: np.ndarray, radii: np.ndarray, box: np.ndarray, pixels: int = 200) -> float:
    """Fraction [1] of the slice's area that no disc covers (periodic in x and y)."""
    xs = (np.arange(pixels) + 0.5) / pixels
    gx, gy = np.meshgrid(xs * box[0], xs * box[1], indexing="ij")
    covered = np.zeros(gx.shape, bool)
    for (cx, cy), r in zip(centres, radii):
        dx = (gx - cx + box[0] / 2) % box[0] - box[0] / 2
        dy = (gy - cy + box[1] / 2) % box[1] - box[1] / 2
        covered |= dx * dx + dy * dy < r * r
    return float(1.0 - covered.mean())


def plot_sections(frames: list[tuple[float, np.ndarray, np.ndarray]], grains: np.ndarray, heights, path,
                  title: str = "") -> list[dict]:
    """One row per frame (strain [1], positions (n, 3) [sigma], box (3,) [sigma]), one column per
    height (a fraction of the box height); returns the porosity of every slice."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle

    cmap = plt.get_cmap("tab20", int(grains.max()) + 1)
    fig, axes = plt.subplots(len(frames), len(heights), figsize=(2.6 * len(heights), 2.6 * len(frames)),
                             squeeze=False)
    out = []
    for i, (strain, pos, box) in enumerate(frames):
        for j, h in enumerate(heights):
            ax = axes[i][j]
            z0 = h * box[2]
            c, r, g = slice_discs(pos, grains, box, z0)
            patches, colours = [], []
            for (cx, cy), rr, gg in zip(c, r, g):  # periodic images near the edges as well
                for sx in (-box[0], 0.0, box[0]):
                    for sy in (-box[1], 0.0, box[1]):
                        if -rr < cx + sx < box[0] + rr and -rr < cy + sy < box[1] + rr:
                            patches.append(Circle((cx + sx, cy + sy), rr))
                            colours.append(cmap(int(gg)))
            ax.add_collection(PatchCollection(patches, facecolors=colours, edgecolors="none"))
            ax.set_xlim(0, box[0])
            ax.set_ylim(0, box[1])
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            phi = porosity(c, r, box)
            out.append({"strain": strain, "height_fraction": h, "z [sigma]": z0, "porosity": phi})
            ax.set_title(f"strain {strain:.2f}, z = {z0:.1f} sigma\npore {100 * phi:.0f} %", fontsize=7)
    fig.suptitle(title or "Cross-sections (grains coloured one by one; white: pores)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return out


def run_sections(run_dir, strains, heights, path) -> list[dict]:
    """Sections of a finished run folder (trajectory.h5, frames.csv) at the frames nearest ``strains``."""
    run_dir = Path(run_dir)
    traj, frames_csv = load_run(run_dir)
    grains = np.array([a.residue.index for a in traj.topology.atoms])
    chosen = []
    for e in strains:
        k = int(np.argmin(np.abs(frames_csv["strain"].to_numpy() - e)))
        if k >= traj.n_frames:
            raise ValueError(f"{run_dir}: frame {k} (strain {e}) is not in the trajectory")
        chosen.append((float(frames_csv["strain"].iloc[k]), traj.xyz[k].astype(float),
                       traj.unitcell_lengths[k].astype(float)))
    return plot_sections(chosen, grains, heights, path, title=f"{run_dir.name}: cross-sections (cf. the paper's Fig. 12)")
