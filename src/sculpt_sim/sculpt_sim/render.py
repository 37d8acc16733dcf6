"""PNG renders of clouds for people: a strip of panels (e.g. start, each grasp, goal).

    sculpt-render cloud.npy [more.npy ...] -o strip.png [--titles a b c]
"""
from __future__ import annotations

import argparse

import numpy as np


def render_strip(clouds, path, titles=None, grasps=None) -> None:
    """One 3D panel per (N, 3) cloud, shared axes, lightness by height (as the paper's Fig. 5).

    ``grasps``: optional list (same length) of 5-vectors drawn as the fingers' closing line.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    clouds = [np.asarray(c) for c in clouds]
    allpts = np.concatenate(clouds)
    lo, hi = allpts.min(0), allpts.max(0)
    centre, span = (lo + hi) / 2, (hi - lo).max() / 2
    fig = plt.figure(figsize=(2.6 * len(clouds), 3.0))
    for i, c in enumerate(clouds):
        ax = fig.add_subplot(1, len(clouds), i + 1, projection="3d")
        ax.scatter(c[:, 0], c[:, 1], c[:, 2], c=c[:, 2], cmap="viridis", s=1,
                   vmin=lo[2], vmax=hi[2])
        if grasps is not None and grasps[i] is not None:
            x, y, z, yaw, w = grasps[i]
            dx, dy = np.cos(yaw) * w / 2, np.sin(yaw) * w / 2
            ax.plot([x - dx, x + dx], [y - dy, y + dy], [z, z], "r-", lw=2)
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
    args = parser.parse_args(argv)
    render_strip([np.load(p) for p in args.clouds], args.output, args.titles)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
