"""The MPM clay (taichi): the faithful clay's schedule, its observation, its reference."""
import numpy as np
import pytest

pytest.importorskip("taichi")

from sculpt_core.cell_config import load_cell  # noqa: E402
from sculpt_core.goals import load_goal  # noqa: E402
from sculpt_core.metrics import chamfer  # noqa: E402
from sculpt_sim.bench_clay import REFERENCE, load_reference, observe  # noqa: E402
from sculpt_sim.clay import make_clay  # noqa: E402
from sculpt_sim.expert import demonstration  # noqa: E402
from sculpt_sim.simulated_cell import SimulatedCell  # noqa: E402

COARSE = dict(n_grid=24, spacing=0.005)         # ~2.5k particles: quick


@pytest.fixture(scope="module")
def cell():
    return load_cell()


def test_mpm_squeeze_keeps_volume_and_narrows_the_clay(cell):
    clay = make_clay("mpm", cell, **COARSE)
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
    # Clay flows out along the finger plane (y), as clay does, not only up.
    assert np.ptp(after[:, 1]) > np.ptp(before[:, 1]) + 0.005
    assert len(clay.surface_cloud(512)) == 512


def test_contact_only_schedule_gives_the_reference_schedules_shape(cell):
    """Skipping the free-space phases, a short settle and quench change nothing measurable."""
    g = [cell.stage.centre[0] + 0.01, cell.stage.centre[1], cell.stage.top_z + 0.02, 0.5, 0.035]
    fast = make_clay("mpm", cell, **COARSE)
    slow = make_clay("mpm", cell, profile="reference", **COARSE)
    a, b = fast.grasp(g), slow.grasp(g)
    assert a["phases"]["approach"] == 0 and b["phases"]["approach"] > 0
    assert a["substeps"] < 0.3 * b["substeps"], (a, b)
    pa, pb = fast.positions(), slow.positions()
    # Same particles, same start: their positions agree to a fraction of the spacing.
    assert np.median(np.linalg.norm(pa - pb, axis=1)) < 0.3 * COARSE["spacing"]
    assert chamfer(observe(pa, 0.005, cell), observe(pb, 0.005, cell, seed=1)) < 0.005


def test_the_return_mapping_without_svd_is_the_svd_ones(cell):
    """polar_plasticity: the rotation and the projected F of the SVD's return mapping, on
    gradients elastic, at yield and past it (deviatoric strain to 4 %), compressed or not."""
    from scipy.spatial.transform import Rotation
    rng = np.random.default_rng(3)
    k = 400
    rot = Rotation.random(k, random_state=4).as_matrix()
    dev = rng.normal(size=(k, 3, 3))
    dev = 0.5 * (dev + dev.transpose(0, 2, 1))
    dev -= np.trace(dev, axis1=1, axis2=2)[:, None, None] / 3 * np.eye(3)
    dev *= (rng.uniform(0, 0.04, k) / np.linalg.norm(dev, axis=(1, 2)))[:, None, None]
    w, v = np.linalg.eigh(dev)
    stretch = np.einsum("kij,kj,klj->kil", v, np.exp(w), v)
    F = rot @ stretch * rng.uniform(0.9, 1.1, k)[:, None, None]      # volume +-30 %
    polar = make_clay("mpm", cell, **COARSE)
    svd = make_clay("mpm", cell, polar_plasticity=False, **COARSE)
    (f_polar, r_polar), (f_svd, r_svd) = polar.return_mapping(F), svd.return_mapping(F)
    assert np.abs(r_polar - r_svd).max() < 2e-5
    assert np.abs(f_polar - f_svd).max() < 2e-5
    yielded = np.abs(f_svd - F).max(axis=(1, 2)) > 1e-3
    assert 0.3 < yielded.mean() < 0.9            # both regimes exercised


def test_the_expert_reaches_each_goal_and_x_matches_the_stored_reference(cell):
    """The shipped profile, full size (~1.5 s a grasp): X's canonical plan from the default
    block gives the first MPM's shape after its first grasp (the stored reference, within 1.5x
    the noise floor of two samplings) and, like the randomised Line and Cone plans, ends near
    its goal: below 9 mm and below 0.6 of the start's CD."""
    states, spacing = load_reference(REFERENCE, cell)
    sim = SimulatedCell(cell, seed=0)
    rng = np.random.default_rng(5)
    for shape in ("x", "line", "cone"):
        sim.reset(0 if shape == "x" else 2)
        goal = load_goal(shape)
        start = chamfer(sim.observe(mode="truth"), goal)
        plan = demonstration(shape, cell.stage.centre, cell.stage.top_z,
                             None if shape == "x" else rng)
        for k, g in enumerate(plan):
            sim.grasp(g)
            if shape == "x" and k == 0:
                ours = observe(sim.clay.positions(), sim.clay.cfg.spacing, cell)
                theirs = observe(states[1], spacing, cell)
                floor = chamfer(theirs, observe(states[1], spacing, cell, seed=1))
                assert chamfer(ours, theirs) < 1.5 * floor, (chamfer(ours, theirs), floor)
        end = chamfer(sim.observe(mode="truth"), goal)
        assert end < 0.009 and end < 0.6 * start, (shape, start, end)


def test_clay_past_the_stage_edge_is_unsupported(cell):
    """The floor is the stage's footprint: a block half over the edge sinks there, further than
    a block resting on the stage settles."""
    clay = make_clay("mpm", cell, **COARSE)
    edge = cell.stage.centre[0] + cell.stage.half_size[0]
    away = [*cell.stage.centre, cell.stage.top_z + 0.3, 0.0, 0.08]     # no contact: it rests

    def sink(centre):
        clay.reset(0, size=[0.06, 0.05, 0.03], centre=centre)
        before = clay.positions()
        for _ in range(2):
            clay.grasp(away)
        return before, before[:, 2] - clay.positions()[:, 2]

    _, resting = sink([edge - 0.03, 0.0])
    before, hanging = sink([edge, 0.0])
    over = before[:, 0] > edge + 0.01
    assert over.sum() > 100
    assert hanging[over].mean() > resting.mean() + 0.002, (hanging[over].mean(), resting.mean())


def test_truth_observation_is_the_surface_the_cameras_see(cell):
    sim = SimulatedCell(cell, backend="mpm", seed=3)
    size = np.asarray(cell.clay.size)
    truth = sim.observe("truth")
    lo, hi = truth.min(axis=0), truth.max(axis=0)
    np.testing.assert_allclose(hi[:2] - lo[:2], size[:2], atol=0.0015)   # the block's faces
    assert hi[2] - cell.stage.top_z == pytest.approx(size[2], abs=0.0015)
    sim.grasp([*cell.stage.centre, cell.stage.top_z + 0.02, 0.7, 0.035])
    for _ in range(2):
        cams = [sim.observe("cameras") for _ in range(2)]
        floor = chamfer(*cams)                    # two looks at one surface
        truth = sim.observe("truth")
        assert chamfer(truth, cams[0]) < 1.5 * floor, (chamfer(truth, cams[0]), floor)
        assert chamfer(truth, cams[0]) < 0.005
        sim.grasp([*cell.stage.centre, cell.stage.top_z + 0.025, -0.6, 0.03])


def test_reset_varies_and_turns_the_block(cell):
    clay = make_clay("mpm", cell, **COARSE)
    clay.reset(1, size=[0.07, 0.05, 0.04], yaw=np.pi / 2)
    p = clay.positions()
    assert np.ptp(p[:, 0]) < 0.055 and np.ptp(p[:, 1]) > 0.06      # turned a quarter
    assert clay.volume == pytest.approx(0.07 * 0.05 * 0.04, rel=0.01)
    clay.reset(2, jitter=0.004)
    assert not np.allclose(clay.block_size, cell.clay.size)
    with pytest.raises(ValueError, match="particles"):
        clay.reset(0, size=[0.2, 0.2, 0.1])
    with pytest.raises(ValueError, match="unknown mpm option"):
        make_clay("mpm", cell, hold=3)
    with pytest.raises(ValueError, match="finger_speed must be > 0"):
        make_clay("mpm", cell, finger_speed=0)
