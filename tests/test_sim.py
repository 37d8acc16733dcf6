"""Simulated cell library: voxel (smoke-test) clay, virtual cameras + perception on the MPM
clay, the expert's plans (on the MPM clay: test_mpm.py)."""
import math

import numpy as np
import pytest

from sculpt_core.cell_config import load_cell
from sculpt_core.metrics import chamfer
from sculpt_sim.clay import make_clay
from sculpt_sim.expert import SHAPES, demonstration
from sculpt_sim.simulated_cell import SimulatedCell


@pytest.fixture(scope="module")
def cell():
    return load_cell()


def random_grasps(rng, n, cell):
    cx, cy = cell.stage.centre
    return [[cx + rng.uniform(-0.03, 0.03), cy + rng.uniform(-0.03, 0.03),
             cell.stage.top_z + rng.uniform(0.017, 0.04), rng.uniform(-1.5, 1.5),
             rng.uniform(0.01, 0.06)] for _ in range(n)]


def test_voxel_conserves_volume_exactly_and_is_deterministic(cell):
    rng = np.random.default_rng(0)
    grasps = random_grasps(rng, 8, cell)
    a, b = make_clay("voxel", cell, seed=3), make_clay("voxel", cell, seed=3)
    v0 = a.voxel_count
    assert a.volume == pytest.approx(0.08 * 0.08 * 0.05, rel=0.01)
    for g in grasps:
        a.grasp(g)
        b.grasp(g)
        assert a.voxel_count == v0
    np.testing.assert_array_equal(a.occ, b.occ)
    # Nothing floats: every voxel rests on the stage or on clay.
    below = np.ones_like(a.occ)
    below[:, :, 1:] = a.occ[:, :, :-1]
    assert not (a.occ & ~below).any()


def test_squeeze_narrows_between_the_fingers_and_raises_the_clay(cell):
    clay = make_clay("voxel", cell)
    g = [*cell.stage.centre, cell.stage.top_z + 0.02, 0.3, 0.03]
    top_before = clay.occupied_centres()[:, 2].max()
    clay.grasp(g)
    u, v, dz = clay._local(g)
    band = (np.abs(v) <= cell.gripper.pad_width / 2)[:, :, None] & \
        (dz >= -cell.gripper.pad_height / 2)[None, None, :]
    # Between the pads (the fingers start at the full opening) only the squeezed slab is left.
    within_opening = np.broadcast_to(
        (np.abs(u) <= cell.gripper.max_opening / 2)[:, :, None], clay.shape)
    occupied_u = np.broadcast_to(np.abs(u)[:, :, None], clay.shape)[
        clay.occ & band & within_opening]
    assert occupied_u.max() <= g[4] / 2 + clay.cfg.voxel       # about the width
    assert clay.occupied_centres()[:, 2].max() > top_before + 0.01   # pushed up
    # ... and out along the finger plane, beyond the block's original extent.
    out_v = np.broadcast_to(np.abs(v)[:, :, None], clay.shape)[clay.occ]
    assert out_v.max() > 0.04 * math.sqrt(2) * 0.95


def test_cameras_and_perception_recover_the_simulated_clay(cell):
    sim = SimulatedCell(cell, seed=1)
    for g in random_grasps(np.random.default_rng(1), 3, cell):
        sim.grasp(g)
    seen = sim.observe(mode="cameras")
    truth = sim.clay.surface_cloud(2048, seed=0)
    assert seen.shape == (2048, 3)
    # Stated error: CD < 6 mm between the fused camera cloud and the simulator's surface
    # (the noise floor of two samplings of one surface is ~3 mm here).
    assert chamfer(seen, truth) < 0.006


def test_goals_are_the_medoids_of_the_experts_results(tmp_path):
    from sculpt_sim.demo_generator import make_goals, medoid
    clouds = [np.zeros((4, 3)), np.full((4, 3), 0.01), np.full((4, 3), 0.012)]
    best, d = medoid(clouds)
    assert best == 1 and d[0, 2] == pytest.approx(chamfer(clouds[0], clouds[2]))
    report = make_goals(seed=0, clay="voxel", candidates=2, out=tmp_path)   # quick clay
    for shape in SHAPES:
        goal = np.load(tmp_path / f"{shape}.npy")
        assert goal.shape == (2048, 3) and report[shape]["candidates"] == 2
        assert report[shape]["cd_to_medoid"][0] > 0


def test_demonstrations_vary_but_stay_valid(cell):
    a = demonstration("cone", cell.stage.centre, cell.stage.top_z, np.random.default_rng(1))
    b = demonstration("cone", cell.stage.centre, cell.stage.top_z, np.random.default_rng(2))
    assert not np.allclose(a, b)
    for g in np.concatenate([a, b]):
        cell.workspace.check_grasp(g)        # inside the workspace
    # --fixed-order: the canonical order in every demonstration, only the jitter varies;
    # shuffled, X starts at +45 and at -45 deg among a few seeds.
    canonical = demonstration("x", cell.stage.centre, cell.stage.top_z, None)
    firsts = set()
    for seed in range(6):
        fixed = demonstration("x", cell.stage.centre, cell.stage.top_z,
                              np.random.default_rng(seed), fixed_order=True)
        turn = np.remainder(fixed[:, 3] - canonical[:, 3] + math.pi / 2, math.pi) - math.pi / 2
        assert np.abs(turn).max() < math.radians(0.8)       # the same yaws, up to the jitter
        assert not np.array_equal(fixed, canonical)
        shuffled = demonstration("x", cell.stage.centre, cell.stage.top_z,
                                 np.random.default_rng(seed))
        firsts.add(int(round(math.degrees(shuffled[0, 3]))))
    assert {45, -45} <= firsts, firsts


