import sys
from pathlib import Path

from setuptools import find_packages, setup

package_name = "sculpt_eval"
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
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="SculptDiff cell developers",
    maintainer_email="sculptdiff-cell@example.org",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="MIT",
    entry_points={
        "console_scripts": [
            "sculpt-eval = sculpt_eval.evaluate:main",
            "sculpt-demo = sculpt_eval.cell_demo:main",
            "sculpt-soak = sculpt_eval.soak:main",
            "sculpt-eval-scaling = sculpt_eval.scaling:main",
            "sculpt-tune-heuristic = sculpt_eval.tune_heuristic:main",
        ],
    },
)
