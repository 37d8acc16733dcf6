"""PNG renders of clouds for people: a strip of panels (e.g. start, each grasp, goal), each a
3D view above a top-view height map (people read shape better from height maps).

    sculpt-render cloud.npy [more.npy ...] -o strip.png [--titles a b c]
"""
from __future__ import annotations

import argparse

import numpy as np


HEIGHT_BIN = 0.003     # m, height-map cell: 2048 points leave a 3 mm grid nearly full


def height_map(cloud: np.ndarray, lo, hi, base_z: float, cell: float = HEIGHT_BIN):
    """(rows, cols) height above ``base_z`` in mm of the highest point per xy cell (NaN where
    no clay). A cell without a point next to clay takes its nearest neighbour's height; the
    base plane's points (at ``base_z``) only mark the footprint, so they never punch holes."""
    from scipy import ndimage
    shape = np.maximum(1, np.ceil((np.asarray(hi) - lo) / cell).astype(int))
    ij = np.clip(((cloud[:, :2] - lo) / cell).astype(int), 0, shape - 1)
    raised = cloud[:, 2] > base_z + 0.0015
    top = np.full(shape, -np.inf)
    np.maximum.at(top, (ij[raised, 0], ij[raised, 1]), (cloud[raised, 2] - base_z) * 1000)
    dist, (ni, nj) = ndimage.distance_transform_edt(~np.isfinite(top), return_indices=True)
    filled = top[ni, nj]
    filled[dist > 1.5] = np.nan          # a gap wider than a cell is not clay
    footprint = np.zeros(shape, bool)
    footprint[ij[:, 0], ij[:, 1]] = True
    filled[footprint & np.isnan(filled)] = 0.0
    return filled.T                       # rows = y, for imshow(origin="lower")


def closing_line(grasp):
    """xs, ys, zs of the segment the fingertips close along (its length: the width)."""
    x, y, z, yaw, w = grasp
    dx, dy = np.cos(yaw) * w / 2, np.sin(yaw) * w / 2
    return [x - dx, x + dx], [y - dy, y + dy], [z, z]


def render_strip(clouds, path, titles=None, grasps=None, base_z: float | None = None) -> None:
    """Per (N, 3) cloud: a 3D panel (lightness by height, as the paper's Fig. 5) above its
    top-view height map (mm above ``base_z``, default the lowest point), shared axes.

    ``grasps``: optional list (same length) of 5-vectors drawn as the fingers' closing line.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    clouds = [np.asarray(c) for c in clouds]
    allpts = np.concatenate(clouds)
    lo, hi = allpts.min(0), allpts.max(0)
    centre, span = (lo + hi) / 2, (hi - lo).max() / 2
    base_z = float(lo[2]) if base_z is None else base_z
    xy_lo, xy_hi = centre[:2] - span, centre[:2] + span
    top_mm = (hi[2] - base_z) * 1000
    fig = plt.figure(figsize=(2.6 * len(clouds), 5.6))
    for i, c in enumerate(clouds):
        hm = fig.add_subplot(2, len(clouds), len(clouds) + i + 1)
        image = hm.imshow(height_map(c, xy_lo, xy_hi, base_z), origin="lower", cmap="viridis",
                          vmin=0, vmax=top_mm, extent=(xy_lo[0], xy_hi[0], xy_lo[1], xy_hi[1]))
        hm.set_xticks([])
        hm.set_yticks([])
        line = None if grasps is None or grasps[i] is None else closing_line(grasps[i])
        if line is not None:
            hm.plot(*line[:2], "r-", lw=2)
        if i == len(clouds) - 1:
            fig.colorbar(image, ax=hm, fraction=0.046, pad=0.04, label="height (mm)")
        ax = fig.add_subplot(2, len(clouds), i + 1, projection="3d")
        ax.scatter(c[:, 0], c[:, 1], c[:, 2], c=c[:, 2], cmap="viridis", s=1,
                   vmin=lo[2], vmax=hi[2])
        if line is not None:
            ax.plot(*line, "r-", lw=2)
        for setter, k in ((ax.set_xlim, 0), (ax.set_ylim, 1), (ax.set_zlim, 2)):
            setter(centre[k] - span, centre[k] + span)
        ax.view_init(elev=55, azim=-60)
        ax.set_axis_off()
        if titles:
            ax.set_title(titles[i], fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Render point clouds (.npy) to a PNG strip.")
    parser.add_argument("clouds", nargs="+")
    parser.add_argument("-o", "--output", required=True)
    parser.add_argument("--titles", nargs="*")
    parser.add_argument("--base-z", type=float, help="height-map zero (default: lowest point)")
    args = parser.parse_args(argv)
    render_strip([np.load(p) for p in args.clouds], args.output, args.titles,
                 base_z=args.base_z)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
