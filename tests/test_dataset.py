"""Dataset files in the authors' layout (both directions) and the sculpt-dataset CLI."""
import math
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from sculpt_msgs_py.grasp import vector_to_grasp
from sculpt_msgs_py.point_cloud2 import arrays_to_cloud
from sculpt_core.demo_files import DatasetError, read_demos, split_of, write_demo
from sculpt_data.dataset_cli import episode_demo, main as dataset_main
from sculpt_robot.recorder import EpisodeRecorder

FIXTURE = Path(__file__).parent / "fixtures" / "replay_x"
N = 64     # points per cloud: the layout does not care, and small files keep this fast


def cloud(seed, n=N):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-0.03, 0.03, (n, 3)) + [0.6, 0.0, 0.12]).astype(np.float32)


def write_authors_trajectory(d: Path, rz_degrees, goal_name="new_goal_unnormalized.npy",
                             seed=0):
    """A trajectory written the way the authors' files are, not through our writer."""
    d.mkdir(parents=True)
    for j in range(len(rz_degrees) + 1):
        s = cloud(seed * 100 + j)
        np.save(d / f"state{j}.npy", s)
        np.save(d / f"pcl_center{j}.npy", s.mean(0))
    for j, rz in enumerate(rz_degrees):
        np.save(d / f"action{j}.npy", np.array([0.6 + 0.01 * j, 0.01, 0.11, rz, 0.02 + j * 1e-3]))
    np.save(d / goal_name, cloud(seed * 100 + 99))


def rz_on_disk(traj: Path, j: int) -> float:
    return float(np.load(traj / f"action{j}.npy")[3])


def same_grasp_yaw(a, b):
    """Yaws that close along one line (a half turn apart is the same grasp)."""
    return abs(math.remainder(a - b, math.pi)) < 1e-9


# The authors' rz (hand rotation from home, deg) and the closing yaw it means (deg):
# the fingers close along base y at home, so yaw = rz + 90, wrapped to [-90, 90).
KNOWN = [(0.0, -90.0), (-90.0, 0.0), (45.0, -45.0), (-45.0, 45.0), (-179.0, -89.0),
         (89.9, -0.1), (-90.1, -0.1), (179.0, 89.0), (-0.001, 89.999)]


def test_authors_files_with_known_grasps_read_back_with_the_right_yaws(tmp_path):
    write_authors_trajectory(tmp_path / "X" / "Train" / "Trajectory0", [rz for rz, _ in KNOWN])
    write_authors_trajectory(tmp_path / "X" / "Test" / "Trajectory1", [10.0], seed=1)
    demos = read_demos(tmp_path)
    (train,) = [d for d in demos if d.split == "Train"]
    yaws = np.degrees(train.actions[:, 3])
    np.testing.assert_allclose(yaws, [y for _, y in KNOWN], atol=1e-9)
    assert ((train.actions[:, 3] >= -math.pi / 2) & (train.actions[:, 3] < math.pi / 2)).all()
    np.testing.assert_allclose(train.actions[:, [0, 1, 2, 4]][0], [0.6, 0.01, 0.11, 0.02])
    assert train.states.shape == (len(KNOWN) + 1, N, 3) and train.goal.shape == (N, 3)
    np.testing.assert_allclose(train.centers[2], train.states[2].mean(0), atol=1e-6)


def test_our_grasps_round_trip_through_the_authors_convention_near_the_wrap(tmp_path):
    eps = 1e-7
    yaws = [-math.pi / 2, -math.pi / 2 + eps, math.pi / 2 - eps, -eps, 0.0, eps, 1.0, -1.3]
    actions = np.array([[0.6, 0.0, 0.12, y, 0.03] for y in yaws])
    states = np.stack([cloud(j) for j in range(len(yaws) + 1)])
    traj = write_demo(tmp_path, "Line", "Train", 3, states, actions, goal=cloud(99))
    for j, y in enumerate(yaws):              # on disk: the hand rotation, rz = yaw - 90 deg
        rz = rz_on_disk(traj, j)
        assert -90 <= rz < 90
        assert same_grasp_yaw(math.radians(rz) + math.pi / 2, y)
    assert rz_on_disk(traj, 4) == pytest.approx(-90.0)      # yaw 0: hand turned -90 deg
    assert rz_on_disk(traj, 0) == pytest.approx(0.0)        # yaw -90: the home hand
    (back,) = read_demos(tmp_path)
    assert (back.shape, back.split, back.name) == ("Line", "Train", "Trajectory3")
    for got, want in zip(back.actions[:, 3], yaws):
        assert same_grasp_yaw(got, want) and -math.pi / 2 <= got < math.pi / 2
    np.testing.assert_allclose(back.actions[5:, 3], yaws[5:], atol=1e-12)   # away from wrap
    np.testing.assert_array_equal(back.states, states)
    np.testing.assert_array_equal(back.goal, cloud(99))
    assert (traj / "new_goal_unnormalized.npy").is_file() and not (traj / "goal.npy").exists()
    np.testing.assert_allclose(np.load(traj / "pcl_center2.npy"), states[2].mean(0), atol=1e-6)


def test_authors_files_round_trip_through_ours_with_rz_near_the_wrap(tmp_path):
    rzs = [-90.0, -89.9999, 89.9999, -0.0001, 0.0, 0.0001, 30.0]
    write_authors_trajectory(tmp_path / "src" / "Cone" / "Train" / "Trajectory0", rzs,
                             goal_name="goal_unnormalized.npy")
    (demo,) = read_demos(tmp_path / "src")
    traj = write_demo(tmp_path / "dst", demo.shape, demo.split, 0, demo.states, demo.actions,
                      demo.goal)
    for j, rz in enumerate(rzs):
        assert rz_on_disk(traj, j) == pytest.approx(rz, abs=1e-9)


def test_flat_layout_is_split_80_20_by_seed_and_repeatably(tmp_path):
    for k in range(10):
        write_authors_trajectory(tmp_path / "X" / f"Trajectory{k}", [5.0, 6.0], seed=k)
    a = read_demos(tmp_path, seed=0)
    assert [d.split for d in a].count("Test") == 2 and len(a) == 10
    assert [d.split for d in a] == [d.split for d in read_demos(tmp_path, seed=0)]
    others = {tuple(d.split for d in read_demos(tmp_path, seed=s)) for s in range(1, 6)}
    assert len(others | {tuple(d.split for d in a)}) > 1        # the seed chooses
    assert [d.name for d in read_demos(tmp_path, splits=("Test",))] == \
        [d.name for d in a if d.split == "Test"]
    # One shape straight under the root: named after the root.
    write_authors_trajectory(tmp_path / "Line" / "Train" / "Trajectory0", [1.0])
    (line,) = read_demos(tmp_path / "Line")
    assert line.shape == "Line" and line.split == "Train"


def test_goal_names_of_each_release_and_our_older_layout_read(tmp_path):
    write_authors_trajectory(tmp_path / "X" / "Train" / "Trajectory0", [1.0],
                             goal_name="goal_unnormalized.npy")
    write_authors_trajectory(tmp_path / "X" / "Train" / "Trajectory1", [1.0], goal_name="g.npy")
    np.save(tmp_path / "X" / "goal.npy", cloud(7))        # our old shape-level goal
    by_name = {d.name: d for d in read_demos(tmp_path)}
    np.testing.assert_array_equal(by_name["Trajectory0"].goal, cloud(99))
    np.testing.assert_array_equal(by_name["Trajectory1"].goal, cloud(7))


def test_our_files_from_before_the_authors_convention_keep_their_yaws(tmp_path):
    """Our older writer: goal.npy in the shape directory, no pcl_center, the closing yaw
    itself (deg) as the fourth value."""
    traj = tmp_path / "X" / "Train" / "Trajectory0"
    write_authors_trajectory(traj, [-60.0, 30.0], goal_name="goal.npy")
    for p in traj.glob("pcl_center*.npy"):
        p.unlink()
    (traj / "goal.npy").rename(tmp_path / "X" / "goal.npy")
    (demo,) = read_demos(tmp_path)
    np.testing.assert_allclose(np.degrees(demo.actions[:, 3]), [-60.0, 30.0])
    assert demo.centers is None


@pytest.mark.parametrize("damage, message", [
    (lambda d: (d / "state1.npy").unlink(), "Trajectory0/state1.npy: missing"),
    (lambda d: (d / "action1.npy").unlink(), "first missing: action1.npy"),
    (lambda d: np.save(d / "action2.npy", np.zeros(5)), "extra: action2.npy"),
    (lambda d: np.save(d / "state0.npy", np.zeros((N, 2))), "state0.npy: shape (64, 2)"),
    (lambda d: np.save(d / "state2.npy", np.zeros((N + 1, 3))), "expected (64, 3) as state0"),
    (lambda d: np.save(d / "action0.npy", np.array([0.6, 0, np.nan, 0, 0.02])),
     "action0.npy: holds NaN"),
    (lambda d: np.save(d / "new_goal_unnormalized.npy", np.full((N, 3), np.inf)),
     "new_goal_unnormalized.npy: holds NaN"),
    (lambda d: (d / "new_goal_unnormalized.npy").unlink(),
     "new_goal_unnormalized.npy: missing"),
    (lambda d: (d / "pcl_center1.npy").unlink(), "pcl_center1.npy: missing"),
    (lambda d: (d / "action0.npy").write_bytes(b"not numpy"), "action0.npy: not a readable"),
])
def test_errors_name_the_first_bad_file(tmp_path, damage, message):
    traj = tmp_path / "X" / "Train" / "Trajectory0"
    write_authors_trajectory(traj, [1.0, 2.0])
    damage(traj)
    with pytest.raises(DatasetError) as err:
        read_demos(tmp_path)
    assert message in str(err.value).replace("\\", "/")


def test_a_missing_split_or_an_empty_dataset_is_an_error(tmp_path):
    write_authors_trajectory(tmp_path / "X" / "Train" / "Trajectory0", [1.0])
    with pytest.raises(DatasetError, match="no Test trajectories"):
        read_demos(tmp_path, splits=("Test",))
    assert len(read_demos(tmp_path, splits=("Train",))) == 1
    with pytest.raises(DatasetError, match="no Trajectory<k> directories"):
        read_demos(tmp_path, shapes=["cone"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="no Trajectory<k> directories"):
        read_demos(tmp_path / "empty")


def record_episode(record_dir: Path, grasps, seed=0, aborted_grasp=None, recapture=False):
    """An episode as the loop records it: goal, a fused state per step, each executed grasp."""
    rec = EpisodeRecorder(record_dir, log=lambda _: None)
    t = 1_000
    path = rec.start("x", arrays_to_cloud(cloud(seed * 100 + 99, 2048), "base"), t)
    states = [cloud(seed * 100, 2048)]
    if recapture:      # a state captured twice before the first grasp: the last one counts
        rec.state({}, arrays_to_cloud(cloud(seed * 100 + 50, 2048), "base"), t := t + 1)
    rec.state({}, arrays_to_cloud(states[0], "base"), t := t + 1)
    for j, g in enumerate(grasps):
        rec.grasp(vector_to_grasp(g), t := t + 1)
        states.append(cloud(seed * 100 + j + 1, 2048))
        rec.state({}, arrays_to_cloud(states[-1], "base"), t := t + 1)
    if aborted_grasp is not None:
        rec.grasp(vector_to_grasp(aborted_grasp), t := t + 1)
    rec.close()
    return path, np.stack(states)


def test_recorded_episodes_become_trajectories_with_the_executed_grasps(tmp_path):
    grasps = np.array([[0.6, 0.01, 0.11, -math.pi / 2, 0.03], [0.61, 0.0, 0.11, 1.2, 0.025],
                       [0.59, -0.01, 0.11, math.pi / 2 - 1e-6, 0.02]])
    first, states = record_episode(tmp_path / "rec", grasps, aborted_grasp=grasps[0],
                                   recapture=True)
    second, _ = record_episode(tmp_path / "rec", grasps[:1], seed=1)
    demo = episode_demo(first, "X", log=lambda _: None)
    np.testing.assert_array_equal(demo.states, states)       # re-capture replaced, abort dropped
    for got, want in zip(demo.actions, grasps):
        np.testing.assert_allclose(got[[0, 1, 2, 4]], want[[0, 1, 2, 4]])
        assert same_grasp_yaw(got[3], want[3])
    out = tmp_path / "data"
    assert dataset_main(["from-bags", str(first), str(second), "--out", str(out),
                         "--shape", "x"]) == 0
    assert dataset_main(["from-bags", str(FIXTURE), "--out", str(out), "--shape", "x"]) == 0
    demos = read_demos(out)
    assert [d.name for d in demos] == ["Trajectory0", "Trajectory1", "Trajectory2"]
    assert [len(d.actions) for d in demos] == [3, 1, 2] and demos[2].states.shape[1:] == (2048, 3)
    for got, want in zip(demos[0].actions[:, 3], grasps[:, 3]):
        assert same_grasp_yaw(got, want)
    # A record directory stands for the episodes in it.
    assert dataset_main(["from-bags", str(tmp_path / "rec"), "--out", str(tmp_path / "all"),
                         "--shape", "x"]) == 0
    assert [len(d.actions) for d in read_demos(tmp_path / "all")] == [3, 1]
    # A flat dataset cannot take a split one's appends (and the other way round).
    assert dataset_main(["from-bags", str(second), "--out", str(out), "--shape", "x",
                         "--split", "Test"]) == 1


def test_from_bags_skips_originals_and_names_bad_episodes_without_a_half_written_batch(
        tmp_path, capsys):
    good, _ = record_episode(tmp_path / "rec", [[0.6, 0.0, 0.12, 0.3, 0.03]])
    original = good.with_name(good.name + ".unfinished")      # what a repair leaves beside it
    shutil.copytree(good, original)
    broken = tmp_path / "rec" / "x_broken"
    broken.mkdir()
    (broken / "x_broken.mcap").write_bytes(b"not an mcap file")
    out = tmp_path / "data"
    assert dataset_main(["from-bags", str(good), str(original), str(broken), "--out", str(out),
                         "--shape", "x"]) == 0
    assert len(read_demos(out)) == 1                          # the original not converted twice
    assert f"skipping {broken}" in capsys.readouterr().out
    assert dataset_main(["from-bags", str(broken), "--out", str(tmp_path / "none"),
                         "--shape", "x"]) == 1              # nothing usable: an error
    assert not (tmp_path / "none").exists()


def test_from_bags_twice_holds_each_episode_once(tmp_path, capsys):
    """The project's fixture converted twice into one dataset, and once more under another
    directory name: one trajectory; --again adds it once more."""
    out = tmp_path / "data"
    assert dataset_main(["from-bags", str(FIXTURE), "--out", str(out), "--shape", "x"]) == 0
    assert dataset_main(["from-bags", str(FIXTURE), "--out", str(out), "--shape", "x"]) == 0
    text = capsys.readouterr().out
    assert f"skipping {FIXTURE}: already in the dataset as {out / 'X' / 'Trajectory0'}" in text
    assert "nothing new" in text
    renamed = tmp_path / "copied_elsewhere"
    shutil.copytree(FIXTURE, renamed)
    assert dataset_main(["from-bags", str(renamed), str(FIXTURE), "--out", str(out),
                         "--shape", "x"]) == 0
    assert [d.name for d in read_demos(out)] == ["Trajectory0"]
    assert dataset_main(["from-bags", str(FIXTURE), "--out", str(out), "--shape", "x",
                         "--again"]) == 0
    first, second = read_demos(out)
    np.testing.assert_array_equal(first.states, second.states)


def test_a_flat_split_stays_put_as_trajectories_are_appended(tmp_path):
    """Each trajectory's split is a function of its own index: appending 20 to 10 moves none,
    and test_fraction of them are in Test at every size."""
    def add(indices):
        for k in indices:
            write_demo(tmp_path, "X", None, k, np.full((2, 4, 3), k, np.float32),
                       [[0.6, 0.0, 0.12, 0.0, 0.03]], np.zeros((4, 3), np.float32))

    add(range(10))
    before = {d.name: d.split for d in read_demos(tmp_path)}
    add(range(10, 30))
    after = {d.name: d.split for d in read_demos(tmp_path)}
    assert {name: after[name] for name in before} == before
    assert list(before.values()).count("Test") == 2 and list(after.values()).count("Test") == 6
    assert after == {f"Trajectory{k}": split_of("X", f"Trajectory{k}", 0.2, 0)
                     for k in range(30)}
    other_seed = {d.name: d.split for d in read_demos(tmp_path, seed=1)}
    assert other_seed != after


def test_cli_validate_info_render_split_and_from_official(tmp_path, capsys):
    src = tmp_path / "release"
    for k in range(5):
        write_authors_trajectory(src / f"Trajectory{k}", [0.0, 45.0], seed=k)
    out = tmp_path / "ours"
    assert dataset_main(["from-official", str(src), "--out", str(out), "--shape", "cone"]) == 0
    demos = read_demos(out)
    assert {d.shape for d in demos} == {"Cone"} and [d.split for d in demos].count("Test") == 1
    assert (out / "Cone" / "Train").is_dir() and (out / "Cone" / "Test").is_dir()
    np.testing.assert_allclose(np.degrees(demos[0].actions[:, 3]), [-90.0, -45.0])
    assert dataset_main(["info", str(out), "--render", str(tmp_path / "png")]) == 0
    text = capsys.readouterr().out
    assert "Cone: 5 trajectories (Train 4, Test 1), 10 grasps" in text
    assert "yaw     -90.000 ..   -45.000 deg" in text
    assert len(list((tmp_path / "png").glob("Cone_*_Trajectory*.png"))) == 5
    flat = {d.name: d.split for d in read_demos(src, seed=3)}
    assert dataset_main(["split", str(src), "--seed", "3"]) == 0       # in place: the same
    assert {d.name: d.split for d in read_demos(src)} == flat          # split, now on disk
    assert dataset_main(["split", str(src)]) == 1                       # already split
    assert dataset_main(["validate", str(src)]) == 0
    np.save(src / "Train" / next(src.glob("Train/*")).name / "state1.npy", np.zeros((3, 3)))
    capsys.readouterr()
    assert dataset_main(["validate", str(src)]) == 1
    assert "state1.npy: shape (3, 3), expected (64, 3) as state0" in capsys.readouterr().err


def test_generated_demos_read_in_the_authors_convention_give_the_expert_grasps(tmp_path):
    from sculpt_sim.demo_generator import generate
    from sculpt_sim.expert import demonstration
    from sculpt_sim.simulated_cell import SimulatedCell
    # The file convention, not the clay, is under test: the smoke-test clay keeps it quick.
    from sculpt_sim.expert import SHAPES
    generate(tmp_path, per_shape=1, shapes=["x"], observation="truth", seed=0, clay="voxel")
    rng = np.random.default_rng([0, SHAPES.index("x"), 0])          # what generate() drew
    sim = SimulatedCell(seed=0, backend="voxel")
    sim.reset(int(rng.integers(1 << 31)), jitter=0.002)
    expert = demonstration("x", sim.cell.stage.centre, sim.cell.stage.top_z, rng)
    traj = tmp_path / "X" / "Train" / "Trajectory0"
    assert (traj / "new_goal_unnormalized.npy").is_file()
    (demo,) = read_demos(tmp_path)
    assert len(demo.actions) == len(expert) > 1
    for j, (got, want) in enumerate(zip(demo.actions, expert)):
        np.testing.assert_allclose(got[[0, 1, 2, 4]], np.asarray(want)[[0, 1, 2, 4]])
        assert same_grasp_yaw(got[3], want[3])
        # The file itself in their convention: the closing axis at rz + 90 deg.
        assert same_grasp_yaw(math.radians(rz_on_disk(traj, j)) + math.pi / 2, want[3])


def test_demonstrations_over_two_workers_are_one_workers(tmp_path):
    """sculpt-gen-demos --workers 2 (Ray) writes the files one worker writes, byte for byte."""
    from sculpt_sim.demo_generator import generate
    for workers in (1, 2):
        generate(tmp_path / str(workers), per_shape=2, shapes=["x", "cone"], observation="truth",
                 seed=3, clay="voxel", workers=workers)
    one = sorted(p.relative_to(tmp_path / "1") for p in (tmp_path / "1").rglob("*.npy"))
    two = sorted(p.relative_to(tmp_path / "2") for p in (tmp_path / "2").rglob("*.npy"))
    assert one == two and len(one) > 10
    for rel in one:
        assert (tmp_path / "1" / rel).read_bytes() == (tmp_path / "2" / rel).read_bytes(), rel


def test_bench_from_bags_conversion_of_ten_episodes(tmp_path, capsys):
    """Prints the figure (never a timed assertion): 10 episodes of 8 grasps -> a dataset."""
    grasps = np.array([[0.6, 0.0, 0.11, 0.3 * j - 1.2, 0.03] for j in range(8)])
    bags = [record_episode(tmp_path / "rec", grasps, seed=k)[0] for k in range(10)]
    t0 = time.perf_counter()
    assert dataset_main(["from-bags", *map(str, bags), "--out", str(tmp_path / "d"),
                         "--shape", "x"]) == 0
    seconds = time.perf_counter() - t0
    assert len(read_demos(tmp_path / "d")) == 10
    with capsys.disabled():
        print(f"\nfrom-bags: 10 episodes x 8 grasps (2048-point states) in {seconds:.2f} s")


def test_from_official_keeps_the_release_split_and_never_collides_names(tmp_path):
    src = tmp_path / "release"
    write_authors_trajectory(src / "X" / "Train" / "Trajectory0", [0.0, 10.0])
    write_authors_trajectory(src / "X" / "Test" / "Trajectory0", [20.0], seed=1)
    write_authors_trajectory(src / "Line" / "Train" / "Trajectory4", [30.0], seed=2)
    out = tmp_path / "ours"
    assert dataset_main(["from-official", str(src), "--out", str(out)]) == 0
    got = {(d.shape, d.split, d.name): d for d in read_demos(out)}
    assert set(got) == {("X", "Train", "Trajectory0"), ("X", "Test", "Trajectory1"),
                        ("Line", "Train", "Trajectory0")}
    np.testing.assert_allclose(np.degrees(got["X", "Test", "Trajectory1"].actions[:, 3]), [-70.0])
    assert rz_on_disk(out / "X" / "Test" / "Trajectory1", 0) == pytest.approx(20.0)
    assert dataset_main(["from-official", str(src), "--out", str(tmp_path / "o2"),
                         "--shape", "x"]) == 1          # two shapes: nothing to rename


def test_a_second_seed_batch_adds_trajectories_beside_the_first(tmp_path):
    from sculpt_sim.demo_generator import main as gen_main
    common = ["--per-shape", "2", "--shapes", "line", "--observation", "truth", "--clay", "voxel"]
    gen_main([str(tmp_path), *common, "--seed", "0"])
    gen_main([str(tmp_path), *common, "--seed", "1", "--first-index", "2"])
    names = sorted(p.relative_to(tmp_path / "Line").as_posix()
                   for p in (tmp_path / "Line").glob("*/Trajectory*"))
    assert names == ["Test/Trajectory1", "Test/Trajectory3", "Train/Trajectory0",
                     "Train/Trajectory2"]
    assert (tmp_path / "expert_report.json").is_file()
    assert (tmp_path / "expert_report_2.json").is_file()
    demos = read_demos(tmp_path)
    assert len(demos) == 4
    # Another seed: other start blocks, so the batch adds new demonstrations, not copies.
    firsts = {d.states[0].tobytes() for d in demos}
    assert len(firsts) == 4
