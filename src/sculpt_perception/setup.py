from setuptools import find_packages, setup

package_name = "sculpt_perception"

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
            "cloud_fusion = sculpt_perception.cloud_fusion_node:main",
            "sculpt-calibrate = sculpt_perception.calibration:main",
            "sculpt-bench-fusion = sculpt_perception.bench:main",
            "sculpt-bench-ingest = sculpt_perception.bench_ingest:main",
        ],
    },
)
