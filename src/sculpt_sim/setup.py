import sys
from pathlib import Path

from setuptools import find_packages, setup

package_name = "sculpt_sim"
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "sculpt_core"))
from share_files import repository_files  # noqa: E402  (a build helper, one copy)

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["reference/*.npz"]},   # sculpt-bench-clay's reference
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        *repository_files(package_name, HERE, "launch", ("sim_cell.launch.xml", "franky_sim_cell.launch.xml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="SculptDiff cell developers",
    maintainer_email="sculptdiff-cell@example.org",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="MIT",
    entry_points={
        "console_scripts": [
            "fake_hardware = sculpt_sim.fake_hardware_node:main",
            "franky_sim = sculpt_sim.franky_arm_node:main",
            "sculpt-bench-clay = sculpt_sim.bench_clay:main",
            "sculpt-gen-demos = sculpt_sim.demo_generator:main",
            "sculpt-render = sculpt_sim.render:main",
            "sculpt-teach-operator = sculpt_sim.teach_operator:main",
        ],
    },
)
