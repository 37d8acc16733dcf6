"""MPM clay backend (taichi): a small smoke test of one squeeze."""
import numpy as np
import pytest

pytest.importorskip("taichi")

from sculpt_msgs_py.cell_config import load_cell  # noqa: E402
from sculpt_sim.clay import make_clay  # noqa: E402


def test_mpm_squeeze_keeps_volume_and_narrows_the_clay():
    cell = load_cell()
    clay = make_clay("mpm", cell, n_grid=24, spacing=0.005)      # ~2.5k particles: quick
    before = clay.positions()
    g = [*cell.stage.centre, cell.stage.top_z + 0.02, 0.0, 0.03]   # close along x

    def extent_in_pad(p):
        band = (np.abs(p[:, 1] - g[1]) < cell.gripper.pad_width / 2) & \
            (p[:, 2] > g[2] - cell.gripper.pad_height / 2)
        return np.ptp(p[band, 0])

    info = clay.grasp(g)
    after = clay.positions()
    assert np.isfinite(after).all()
    assert abs(info["volume_ratio"] - 1) < 0.01                  # volume within 1 %
    w0, w1 = extent_in_pad(before), extent_in_pad(after)
    # Coarse smoke-test grid (dx 6.7 mm): narrowed by a fifth of the way to the width at least.
    assert w1 < w0 - 0.2 * (w0 - g[4]), (w0, w1)
    assert len(clay.surface_cloud(512)) == 512
