import sys
from pathlib import Path

from setuptools import find_packages, setup

package_name = "sculpt_policy"
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "sculpt_core"))
from share_files import repository_files  # noqa: E402  (a build helper, one copy)

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        # the shipped checkpoints: what loading reads, and how they were trained
        *repository_files(package_name, HERE, "models",
                          ("*/config.json", "*/model.safetensors", "*/train_log.csv")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="SculptDiff cell developers",
    maintainer_email="sculptdiff-cell@example.org",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="MIT",
    entry_points={
        "console_scripts": [
            "policy_server = sculpt_policy.server_node:main",
            "sculpt-train = sculpt_policy.train:main",
            "sculpt-distill = sculpt_policy.distill:main",
            "sculpt-bench-policy = sculpt_policy.bench:main",
            "sculpt-load-policy = sculpt_policy.load_test:main",
            "sculpt-probe-policy = sculpt_policy.probe:main",
        ],
    },
)
