from setuptools import find_packages, setup

package_name = "tplat_sensing"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={"tplat_sensing": ["data/*.yaml", "py.typed", "bag/msgdefs/*/*.msg"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        (
            "share/" + package_name + "/config",
            ["config/lengths.yaml", "config/pose.yaml", "config/sensing.yaml", "config/controller.yaml"],
        ),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="tplat developers",
    maintainer_email="tplat-dev@example.org",
    description="T-Platform physics models and self-sensing estimators",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "tplat = tplat_sensing.cli:main",
            "lengths_node = tplat_sensing.ros.lengths_node:main",
            "pose_node = tplat_sensing.ros.pose_node:main",
            "sensing_node = tplat_sensing.ros.sensing_node:main",
            "controller_node = tplat_sensing.ros.controller_node:main",
        ]
    },
)
